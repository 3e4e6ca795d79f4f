// A stage that takes only pose targets (as the SmarPod C API: Smarpod_Move without waiting, no velocity
// call) is driven by the servo with streamed targets, the pose each twist reaches in one period, under the
// same speed and workspace checks: it converges as the velocity-controlled stage does.
#include "servo_scenario.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <random>

namespace semvs {
namespace {

SimulatedStageOptions poseTargetsOnly() {
  SimulatedStageOptions o;
  o.pose_targets_only = true;
  return o;
}

TEST(PoseTargetServoRegression, StageWithoutVelocityControlRefusesTwists) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  SimulatedStage stage(clock, poseTargetsOnly());
  EXPECT_FALSE(stage.supportsVelocity());
  vpColVector xi(6, 0.0);
  xi[0] = 1e-6;
  EXPECT_EQ(stage.setVelocity(xi, TwistFrame::kBase).code(), StatusCode::kNotSupported);
  EXPECT_EQ(stage.moveStatus(), MoveStatus::kStopped);
  SimulatedStage velocity(clock);
  EXPECT_TRUE(velocity.supportsVelocity());
}

TEST(PoseTargetServoRegression, StreamedTargetsConvergeFromSeededStarts) {
  const Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  std::mt19937 gen(7);
  int converged = 0;
  const int runs = 4;
  const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, HybridServoOptions{});
  for (int k = 0; k < runs; ++k) {
    Scene s = scene;
    s.stage.initial_pose = test::randomStart(scene.stage.desired_pose, gen);
    int moves = 0;
    const test::ScenarioResult r = test::runScenario(
        s, HybridServoOptions{}, desired,
        [&](Simulation&, const ServoIteration& it) { moves += it.phase != "register" ? 1 : 0; }, nullptr, {},
        poseTargetsOnly());
    SCOPED_TRACE(testing::Message() << "start " << s.stage.initial_pose.toString() << ": "
                                    << r.summary.brief() << ", error " << r.error.toString());
    EXPECT_GT(moves, 0);
    EXPECT_EQ(r.summary.stage_limit_violations, 0);
    EXPECT_EQ(r.stage_interventions, 0);
    EXPECT_EQ(r.status_after_run, MoveStatus::kStopped);
    if (r.summary.converged && test::withinIssueTolerances(r.error)) ++converged;
  }
  EXPECT_EQ(converged, runs);
}

}  // namespace
}  // namespace semvs
