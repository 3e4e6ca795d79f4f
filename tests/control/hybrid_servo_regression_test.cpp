// The hybrid 6-DoF law on the simulated SEM: 1000x, 1024x768, scan speed 2 noise, desired pose
// tilted 5 deg. 50 seeded starts in the servo's test box, 20 at 5000x, the photometric-only law against
// depth, desired poses out of focus on either side (including a start at the mirror depth), and faults that
// must stop the stage.
#include "semvs/devices/forwarding_microscope.hpp"
#include "semvs/devices/forwarding_stage.hpp"
#include "servo_scenario.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

namespace semvs {
namespace {

Scene defaultScene() {
  return loadScene(test::dataPath("scenes/default.yaml"));
}

void printRun(int k, const test::ScenarioResult& r) {
  const StagePose& e = r.error;
  std::printf(
      "start %2d %s %3d it  x %5.1f nm  y %5.1f nm  z %5.2f um  rx %7.4f  ry %7.4f  rz %7.4f deg  %s\n", k,
      test::withinIssueTolerances(e) ? "ok " : "BAD", r.summary.iterations, e.x * 1e9, e.y * 1e9, e.z * 1e6,
      e.rx_deg, e.ry_deg, e.rz_deg, r.summary.toString().c_str());
  std::fflush(stdout);
}

TEST(HybridServoRegression, FiftySeededStartsConverge) {
  Scene scene = defaultScene();
  ASSERT_EQ(scene.sem.magnification, 1000);
  ASSERT_EQ(scene.sem.scan_speed, 2);
  ASSERT_EQ(scene.stage.desired_pose.rx_deg, 5.0);
  std::mt19937 gen(2024);
  int good = 0, violations = 0;
  StagePose worst;
  std::vector<double> sv_min;
  const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, HybridServoOptions());
  std::vector<int> iterations;
  for (int k = 0; k < 50; ++k) {
    scene.stage.initial_pose = test::randomStart(scene.stage.desired_pose, gen);
    scene.sem.seed = 100 + k;
    const test::ScenarioResult r = test::runScenario(scene, HybridServoOptions(), desired);
    iterations.push_back(r.summary.iterations);
    printRun(k, r);
    const bool ok =
        r.summary.converged && r.summary.iterations <= 300 && test::withinIssueTolerances(r.error);
    good += ok;
    violations += r.summary.stage_limit_violations + r.stage_interventions;
    const StagePose& e = r.error;
    worst = {std::max(worst.x, std::abs(e.x)),           std::max(worst.y, std::abs(e.y)),
             std::max(worst.z, std::abs(e.z)),           std::max(worst.rx_deg, std::abs(e.rx_deg)),
             std::max(worst.ry_deg, std::abs(e.ry_deg)), std::max(worst.rz_deg, std::abs(e.rz_deg))};
    ASSERT_EQ(r.summary.jacobian_singular_values.size(), 6u);
    sv_min.push_back(r.summary.jacobian_singular_values.back());
  }
  std::sort(iterations.begin(), iterations.end());
  std::printf(
      "%d / 50 converged within the tolerances, median %.1f iterations; worst |error| %s; smallest singular "
      "value %.3g .. %.3g\n",
      good, 0.5 * (iterations[24] + iterations[25]), worst.toString().c_str(),
      *std::min_element(sv_min.begin(), sv_min.end()), *std::max_element(sv_min.begin(), sv_min.end()));
  EXPECT_GE(good, 48);
  EXPECT_EQ(violations, 0);
}

// 5000x (field 22.8 x 17.1 um, DOF 6.7 um), the desired pose tilted 5 deg: 20 seeded starts within +-4 um in
// x, y and +-20 um in z (the desired view inside the field), +-10 deg about the beam, +-3 deg in rx, ry: at
// least 19 within the tolerances, converged, and no stage-limit intervention.
TEST(HybridServoRegression, At5000xNineteenOfTwentyStartsInTheFieldConverge) {
  Scene scene = loadScene(test::dataPath("scenes/gold_5000x.yaml"));
  ASSERT_EQ(scene.sem.magnification, 5000);
  scene.stage.desired_pose = StagePose{0, 0, 0, 5.0, 0, 0};
  std::mt19937_64 gen(5000);
  std::uniform_real_distribution<double> u(-1, 1);
  const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, HybridServoOptions());
  int good = 0, violations = 0;
  std::vector<int> iterations;
  for (int k = 0; k < 20; ++k) {
    const StagePose& d = scene.stage.desired_pose;
    scene.stage.initial_pose = {d.x + 4e-6 * u(gen),   d.y + 4e-6 * u(gen),   d.z + 20e-6 * u(gen),
                                d.rx_deg + 3 * u(gen), d.ry_deg + 3 * u(gen), d.rz_deg + 10 * u(gen)};
    scene.sem.seed = 500 + k;
    const test::ScenarioResult r = test::runScenario(scene, HybridServoOptions(), desired);
    printRun(k, r);
    iterations.push_back(r.summary.iterations);
    good += r.summary.converged && test::withinIssueTolerances(r.error);
    violations += r.summary.stage_limit_violations + r.stage_interventions;
  }
  std::sort(iterations.begin(), iterations.end());
  std::printf("5000x: %d / 20 converged within the tolerances, %d to %d iterations (median %.1f)\n", good,
              iterations.front(), iterations.back(), 0.5 * (iterations[9] + iterations[10]));
  EXPECT_GE(good, 19);
  EXPECT_EQ(violations, 0);
}

TEST(HybridServoRegression, PhotometricOnlyLawDoesNotCorrectDepth) {
  Scene scene = defaultScene();
  std::mt19937 gen(77);
  // The photometric-only law acquires the desired view as the hybrid one does (same wobble and levels).
  const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, HybridServoOptions());
  for (int k = 0; k < 4; ++k) {
    scene.stage.initial_pose = test::randomStart(scene.stage.desired_pose, gen);
    // A clear depth offset, either sign.
    scene.stage.initial_pose.z = (k % 2 ? -1 : 1) * (25e-6 + 8e-6 * k);
    scene.sem.seed = 300 + k;
    HybridServoOptions o;
    o.law = ServoLaw::kPhotometricOnly;
    const test::ScenarioResult r = test::runScenario(scene, o, desired);
    printRun(k, r);
    // Depth stays where the start put it: no vz is ever commanded. (Whether the in-plane DoFs converge
    // with the blur mismatch is not asked; the runs print it.)
    // (The pivot may move by a fraction of a micrometre in z as the rotations about the point on the axis
    // are corrected; the depth error itself stays.)
    EXPECT_NEAR(r.error.z, scene.stage.initial_pose.z, 1e-6);
    EXPECT_GT(std::abs(r.error.z), 20e-6);
    EXPECT_GT(r.summary.iterations, 4);
    // The same start with the hybrid law corrects it.
    const test::ScenarioResult h = test::runScenario(scene, HybridServoOptions(), desired);
    printRun(k, h);
    EXPECT_LT(std::abs(h.error.z), 1e-6);
  }
}

TEST(HybridServoRegression, DesiredPoseInFocusAndOutOfFocusOnEitherSide) {
  // Desired focus errors 0, +20 um (sample nearer than the focus plane) and -20 um; starts include the
  // mirror depth (same sharpness, other side of focus), where a law on G alone would stop.
  for (double dz : {0.0, 20e-6, -20e-6}) {
    Scene scene = defaultScene();
    scene.stage.desired_pose.z = dz;
    std::mt19937 gen(dz > 0 ? 11 : dz < 0 ? 12 : 13);
    const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, HybridServoOptions());
    for (int k = 0; k < 3; ++k) {
      scene.stage.initial_pose = test::randomStart(scene.stage.desired_pose, gen);
      if (k == 0) scene.stage.initial_pose.z = -dz;  // the mirror depth (for dz = 0: focus itself)
      scene.sem.seed = 400 + k;
      const test::ScenarioResult r = test::runScenario(scene, HybridServoOptions(), desired);
      std::printf("desired z %+.0f um, start z %+.1f um: ", dz * 1e6, scene.stage.initial_pose.z * 1e6);
      printRun(k, r);
      SCOPED_TRACE(testing::Message() << "desired z " << dz << " start " << k);
      EXPECT_TRUE(r.summary.converged) << r.summary.toString();
      EXPECT_TRUE(test::withinIssueTolerances(r.error)) << r.error.toString();
    }
  }
}

// Runs the default scene and injects a fault after `at` closed-loop iterations; checks the stop.
struct FaultRun {
  test::ScenarioResult result;
  int fault_iteration = -1;
  double fault_time = 0;
  StagePose pose_at_fault;
};

FaultRun runWithFault(const std::function<void(Simulation&)>& inject, int at = 12,
                      const test::MicroscopeWrapper& wrap = {}) {
  Scene scene = defaultScene();
  FaultRun f;
  f.result = test::runScenario(
      scene, HybridServoOptions(),
      [&](Simulation& sim, const ServoIteration& it) {
        if (it.iteration == at) {
          inject(sim);
          f.fault_iteration = it.iteration;
          f.fault_time = sim.clock->now();
          f.pose_at_fault = sim.stage->currentPose();
        }
      },
      nullptr, wrap);
  return f;
}

// Stopped means stopped: after run() the stage says kStopped and its true pose stays put while the clock
// runs on for a second (zero velocity, not a slow creep).
void expectStageStopped(const test::ScenarioResult& r) {
  EXPECT_EQ(r.status_after_run, MoveStatus::kStopped);
  EXPECT_EQ(r.drift_after_run, 0.0) << "metres moved in the second after the stop";
  EXPECT_EQ(r.drift_after_run_rad, 0.0) << "rotation entries changed in the second after the stop";
}

void expectStoppedWithinOneCycle(const FaultRun& f, StopReason reason, const std::string& words) {
  EXPECT_FALSE(f.result.summary.converged);
  EXPECT_EQ(f.result.summary.stop_reason, reason) << f.result.summary.toString();
  EXPECT_NE(f.result.summary.message.find(words), std::string::npos) << f.result.summary.message;
  // The loop stops on the iteration that sees the fault: no further command.
  EXPECT_EQ(f.result.summary.iterations, f.fault_iteration) << f.result.summary.toString();
  expectStageStopped(f.result);
  EXPECT_TRUE(f.result.summary.working_distance_restored) << f.result.summary.message;
  EXPECT_EQ(f.result.working_distance_after_run, f.result.desired_working_distance);
  std::printf("%s -> %s\n", words.c_str(), f.result.summary.toString().c_str());
}

// The SEM's slow image drift on a slow scan (HybridServoOptions::drift_gain; docs/servo.md, "Image drift"):
// at scan speed 5 (1.4 s frames) and 2 nm/s the proportional law alone settles about 2 v T = 5.6 nm behind
// the view, more than converge_translation (4 nm); the integral of the finest rung's steps takes that over.
struct DriftRun {
  test::ScenarioResult result;
  double last_step_nm = 0;  // |x, y| of the last iteration's estimated remaining displacement
};
DriftRun driftingRun(double drift_gain) {
  Scene scene = defaultScene();
  scene.sem.scan_speed = 5;
  scene.sem.drift_speed = 2e-9;
  HybridServoOptions o;
  o.drift_gain = drift_gain;
  o.max_iterations = 120;
  const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, o);
  DriftRun d;
  ServoIteration last;
  d.result = test::runScenario(scene, o, desired, [&](Simulation&, const ServoIteration& it) { last = it; });
  d.last_step_nm = std::hypot(last.step(0), last.step(1)) * 1e9;
  printRun(0, d.result);
  std::printf("drift_gain %.2f: last step %.2f nm, stage error x %.1f y %.1f nm\n", drift_gain,
              d.last_step_nm, d.result.stage_error.x * 1e9, d.result.stage_error.y * 1e9);
  return d;
}

TEST(HybridServoRegression, ADriftingViewIsFollowedWithoutLagByTheStepsIntegral) {
  const DriftRun with = driftingRun(HybridServoOptions().drift_gain);
  EXPECT_TRUE(with.result.summary.converged) << with.result.summary.toString();
  EXPECT_TRUE(test::withinIssueTolerances(with.result.error)) << with.result.error.toString();
  EXPECT_LT(std::abs(with.result.error.x), 2e-9);
  EXPECT_LT(std::abs(with.result.error.y), 2e-9);
  EXPECT_LT(with.last_step_nm, 3.0);
  // Without the integral the loop lags the view by about 2 v T: the same test would fail.
  const DriftRun without = driftingRun(0.0);
  EXPECT_GT(without.last_step_nm, 3.5);
}

// An image drift of 100 nm/s (the scene file's limit is one pixel a second) smears each frame by 22 nm and
// the loop loses the view: the residual stays at about twice the noise's. Before the residual test of the
// stop rule (HybridServoOptions::max_residual_ratio) this run was declared converged with the view 2.8 um
// off and rx 0.93 deg.
TEST(HybridServoRegression, AViewLostToAFastDriftIsNotDeclaredConverged) {
  Scene scene = defaultScene();
  scene.sem.drift_speed = 1e-7;
  // The desired view acquired in the run's own simulation, as semvs-servo does (one clock, one drift).
  const test::ScenarioResult r = test::runScenario(scene, HybridServoOptions());
  printRun(0, r);
  EXPECT_FALSE(r.summary.converged);
  EXPECT_EQ(r.summary.stop_reason, StopReason::kIterationBudget);
  EXPECT_NE(r.summary.message.find("photometric residual"), std::string::npos) << r.summary.message;
  EXPECT_EQ(r.summary.stage_limit_violations + r.stage_interventions, 0);
  // Without the residual test the same run is declared converged, outside the tolerances.
  HybridServoOptions off;
  off.max_residual_ratio = 0;
  const test::ScenarioResult before = test::runScenario(scene, off);
  printRun(1, before);
  EXPECT_TRUE(before.summary.converged && !test::withinIssueTolerances(before.error));
}

TEST(HybridServoRegression, BlankFrameStopsTheStage) {
  const FaultRun f = runWithFault([](Simulation& sim) { sim.sem->injectFault(SemFault::kBlankFrame); });
  expectStoppedWithinOneCycle(f, StopReason::kLostTexture, "blank frame");
}

TEST(HybridServoRegression, SaturatedFrameStopsTheStage) {
  const FaultRun f = runWithFault([](Simulation& sim) { sim.sem->injectFault(SemFault::kSaturatedFrame); });
  expectStoppedWithinOneCycle(f, StopReason::kLostTexture, "saturated frame");
}

TEST(HybridServoRegression, FrameTimeoutStopsTheStage) {
  const FaultRun f = runWithFault([](Simulation& sim) { sim.sem->injectFault(SemFault::kFrameTimeout); });
  expectStoppedWithinOneCycle(f, StopReason::kFrameFailure, "timeout");
}

// A frame that does not come blocks acquire() for the frame time and the frame timeout (2.2 s): the stage's
// watchdog, armed by the servo at a frame and a half, must stop it long before, so that it moves by at most
// the command timeout times the servo's speed (plus the ramp down), not for the whole wait. A start 40 um
// out of focus without registration: the depth law's first command is 73 um/s, and the next frame times out.
TEST(HybridServoRegression, FrameTimeoutMovesTheStageByAtMostTheCommandTimeoutTimesTheSpeed) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = scene.stage.desired_pose;
  scene.stage.initial_pose.z += 40e-6;
  HybridServoOptions o;
  o.coarse_registration = false;
  o.max_iterations = 15;
  double frame_time = 0, frame_timeout = 0, fault_time = 0, speed = 0;
  StagePose pose_at_fault;
  StageLimits limits;
  std::shared_ptr<SimulatedStage> stage;
  const test::ScenarioResult r = test::runScenario(scene, o, [&](Simulation& sim, const ServoIteration& it) {
    if (stage || it.command.head<3>().norm() < 0.4 * o.max_linear_speed) return;
    sim.sem->injectFault(SemFault::kFrameTimeout);
    speed = it.command.head<3>().norm();
    frame_time = sim.sem->frameTime();
    frame_timeout = sim.sem->limits().frame_timeout;
    fault_time = sim.clock->now();
    pose_at_fault = sim.stage->currentPose();
    limits = sim.stage->limits();
    stage = sim.stage;
  });
  ASSERT_TRUE(stage) << "no command reached 90 % of the speed limit: " << r.summary.toString();
  EXPECT_EQ(r.summary.stop_reason, StopReason::kFrameFailure) << r.summary.toString();
  const double timeout = std::max(1.5 * frame_time, frame_time + 0.1);  // 0.33 s
  const double vmax = o.max_linear_speed;
  const double bound = timeout * vmax + 0.5 * vmax * vmax / limits.max_linear_acceleration;
  const StagePose& d = scene.stage.desired_pose;  // the end pose is desired + error
  const StagePose& e = r.error;
  const double travel =
      std::sqrt(std::pow(d.x + e.x - pose_at_fault.x, 2) + std::pow(d.y + e.y - pose_at_fault.y, 2) +
                std::pow(d.z + e.z - pose_at_fault.z, 2));
  std::printf("frame timeout after a %.1f um/s command: the platform travelled %.2f um (bound %.2f um)\n",
              speed * 1e6, travel * 1e6, bound * 1e6);
  EXPECT_LE(travel, bound + 2e-9);
  // Without the watchdog the command would have run for the whole wait: the bound is what tells them apart.
  EXPECT_GT(speed * (frame_time + frame_timeout), 3 * bound);
  // And it was at rest long before acquire() gave up: from the timeout and the ramp down on, nothing moves.
  const double ramp_down =
      std::max(vmax / limits.max_linear_acceleration, o.max_angular_speed / limits.max_angular_acceleration);
  const double t_rest = fault_time + timeout + ramp_down + 1e-3;
  const double t_gave_up = fault_time + frame_time + frame_timeout;
  ASSERT_LT(t_rest, t_gave_up);
  EXPECT_LE((toEigen(stage->platformPoseAt(t_rest)) - toEigen(stage->platformPoseAt(t_gave_up)))
                .cwiseAbs()
                .maxCoeff(),
            1e-12);
}

TEST(HybridServoRegression, StageFaultStopsTheStage) {
  const FaultRun f =
      runWithFault([](Simulation& sim) { sim.stage->injectFault(StageFault::kCommunicationFailed); });
  expectStoppedWithinOneCycle(f, StopReason::kStageFault, "communication");
}

TEST(HybridServoRegression, EndstopStopsTheLoop) {
  const FaultRun f =
      runWithFault([](Simulation& sim) { sim.stage->injectFault(StageFault::kEndstop, 1, 0.05); });
  EXPECT_FALSE(f.result.summary.converged);
  EXPECT_EQ(f.result.summary.stop_reason, StopReason::kStageFault) << f.result.summary.toString();
  EXPECT_LE(f.result.summary.iterations, f.fault_iteration + 1) << f.result.summary.toString();
  expectStageStopped(f.result);
  std::printf("endstop -> %s\n", f.result.summary.toString().c_str());
}

TEST(HybridServoRegression, RefusedSettingMidRunIsRestoredOnTheRetry) {
  // The loop's own setting is refused (frame failure), then the first restore of W too: the retry restores.
  const FaultRun f = runWithFault([](Simulation& sim) { sim.sem->injectFault(SemFault::kSetRefused, 2); });
  EXPECT_EQ(f.result.summary.stop_reason, StopReason::kFrameFailure) << f.result.summary.toString();
  EXPECT_EQ(f.result.summary.iterations, f.fault_iteration);
  EXPECT_EQ(f.result.working_distance_after_run, f.result.desired_working_distance);
  EXPECT_TRUE(f.result.summary.working_distance_restored) << f.result.summary.message;
  expectStageStopped(f.result);
  std::printf("refused twice -> %s\n", f.result.summary.toString().c_str());
}

TEST(HybridServoRegression, FailedRestoreAfterAFaultIsReported) {
  // Refused three times: the loop's setting, the restore and its retry. The SEM is left off W: say so.
  const FaultRun f = runWithFault([](Simulation& sim) { sim.sem->injectFault(SemFault::kSetRefused, 3); });
  EXPECT_EQ(f.result.summary.stop_reason, StopReason::kFrameFailure) << f.result.summary.toString();
  EXPECT_NE(f.result.working_distance_after_run, f.result.desired_working_distance);
  EXPECT_FALSE(f.result.summary.working_distance_restored);
  EXPECT_FALSE(f.result.summary.ok());
  EXPECT_NE(f.result.summary.message.find("working distance not restored"), std::string::npos)
      << f.result.summary.message;
  EXPECT_NE(f.result.summary.toString().find("communication failed"), std::string::npos)
      << f.result.summary.toString();
  expectStageStopped(f.result);
  std::printf("refused three times -> %s\n", f.result.summary.toString().c_str());
}

// Refuses every setting of exactly `refused` metres (the desired working distance: only the restore asks for
// it).
class RefusesOneSetting : public ForwardingMicroscope {
 public:
  RefusesOneSetting(Microscope& inner, double refused) : ForwardingMicroscope(inner), refused_(refused) {}
  Status setWorkingDistance(double m) override {
    if (m == refused_) {
      ++refusals;
      return Status(StatusCode::kCommunicationFailed, "SEM: setting the working distance failed (test)");
    }
    return inner_.setWorkingDistance(m);
  }
  int refusals = 0;

 private:
  double refused_;
};

TEST(HybridServoRegression, ConvergedRunWithFailedRestoreIsNotOk) {
  RefusesOneSetting* seen = nullptr;
  const FaultRun f = runWithFault([](Simulation&) {}, -1,
                                  [&](SimulatedSem& sem) {
                                    auto m = std::make_unique<RefusesOneSetting>(sem, sem.workingDistance());
                                    seen = m.get();
                                    return std::unique_ptr<Microscope>(std::move(m));
                                  });
  const ServoSummary& s = f.result.summary;
  EXPECT_TRUE(s.converged) << s.toString();  // the stage did reach the goal
  ASSERT_NE(seen, nullptr);
  EXPECT_EQ(seen->refusals, 2) << "one restore and one retry";
  EXPECT_FALSE(s.working_distance_restored);
  EXPECT_FALSE(s.ok()) << "semvs-servo exits 1 on !ok()";
  EXPECT_NE(s.message.find("working distance not restored"), std::string::npos) << s.message;
  EXPECT_NE(f.result.working_distance_after_run, f.result.desired_working_distance);
  expectStageStopped(f.result);
  std::printf("restore refused -> %s\n", s.toString().c_str());
}

// A stage whose link dies in the middle of an iteration, after the pose was read: from the first
// reachability query on, every call fails as a dead link does (a remote stage answers "not reachable" when
// it cannot be asked). The loop must report a stage fault with the link's words, not a workspace limit.
class LinkDiesMidIteration : public ForwardingStage {
 public:
  using ForwardingStage::ForwardingStage;
  std::atomic<bool> armed{false};
  bool isPoseReachable(const StagePose& pose) const override {
    if (armed) dead_ = true;
    return !dead_ && inner_.isPoseReachable(pose);
  }
  Status getPose(StagePose* p) override { return dead_ ? lost() : inner_.getPose(p); }
  Status setVelocity(const vpColVector& t, TwistFrame f, vpColVector* a = nullptr) override {
    return dead_ ? lost() : inner_.setVelocity(t, f, a);
  }
  Status stop() override { return dead_ ? lost() : inner_.stop(); }

 private:
  static Status lost() { return Status(StatusCode::kCommunicationFailed, "stage link lost (test)"); }
  mutable std::atomic<bool> dead_{false};
};

TEST(HybridServoRegression, LinkLostMidIterationIsAStageFaultNotAWorkspaceLimit) {
  LinkDiesMidIteration* link = nullptr;
  const test::ScenarioResult r = test::runScenario(
      defaultScene(), HybridServoOptions(),
      [&](Simulation&, const ServoIteration& it) {
        if (it.iteration == 12) link->armed = true;
      },
      nullptr, {}, {},
      [&](SimulatedStage& stage) {
        auto s = std::make_unique<LinkDiesMidIteration>(stage);
        link = s.get();
        return std::unique_ptr<Stage>(std::move(s));
      });
  const ServoSummary& s = r.summary;
  EXPECT_FALSE(s.converged);
  EXPECT_EQ(s.stop_reason, StopReason::kStageFault) << s.toString();
  EXPECT_NE(s.message.find("stop() failed"), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("stage link lost"), std::string::npos) << s.message;
  EXPECT_LE(s.iterations, 13) << s.toString();
  std::printf("link lost -> %s\n", s.toString().c_str());
}

}  // namespace
}  // namespace semvs
