// The stage-side pose prediction the servo checks its commands with: the chart's translation moves with the
// pivot's velocity (plus w x t for a fixed pivot), the rotation turns by w dt about the base axes, and a
// command that would leave the limits is refused.
#include "semvs/devices/stage_prediction.hpp"
#include "semvs/core/clock.hpp"
#include "semvs/devices/sim/simulated_stage.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>

namespace semvs {
namespace {

using Vector6 = Eigen::Matrix<double, 6, 1>;

TEST(StagePrediction, RelativePivotTranslatesWithVAndTurnsByWdt) {
  const StagePose pose{1e-3, -2e-3, 0.5e-3, 0, 0, 5};
  Vector6 xi;
  xi << 10e-6, -20e-6, 5e-6, 0, 0, 0.01;  // rad/s about z
  const StagePose p = predictPose(pose, xi, 0.3, PivotMode::kRelative);
  EXPECT_NEAR(p.x, 1e-3 + 3e-6, 1e-15);
  EXPECT_NEAR(p.y, -2e-3 - 6e-6, 1e-15);
  EXPECT_NEAR(p.z, 0.5e-3 + 1.5e-6, 1e-15);
  EXPECT_NEAR(p.rx_deg, 0, 1e-12);
  EXPECT_NEAR(p.ry_deg, 0, 1e-12);
  EXPECT_NEAR(p.rz_deg, 5 + 0.003 * 180 / M_PI, 1e-9);
}

TEST(StagePrediction, FixedPivotAddsTheRotationOfTheChartTranslation) {
  // With a fixed pivot the chart's t is the displacement of the platform point at c + t: it moves with
  // v + w x t.
  const StagePose pose{2e-3, 0, 0, 0, 0, 0};
  Vector6 xi;
  xi << 0, 0, 0, 0, 0, 0.02;
  const StagePose p = predictPose(pose, xi, 0.5, PivotMode::kFixed);
  EXPECT_NEAR(p.x, 2e-3, 1e-15);
  EXPECT_NEAR(p.y, 0.02 * 2e-3 * 0.5, 1e-15);  // (w x t)_y = wz tx
  EXPECT_NEAR(p.rz_deg, 0.01 * 180 / M_PI, 1e-9);
  // The same command with a relative pivot only turns.
  const StagePose r = predictPose(pose, xi, 0.5, PivotMode::kRelative);
  EXPECT_EQ(r.y, 0);
}

TEST(StagePrediction, CommandLeavingTheLimitsIsRefused) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  SimulatedStage stage(clock);
  const StagePose near_edge{stage.limits().max.x - 1e-6, 0, 0, 0, 0, 0};
  Vector6 xi = Vector6::Zero();
  xi(0) = 10e-6;  // 10 um/s towards the edge 1 um away
  StagePose next;
  EXPECT_FALSE(predictedPoseAllowed(stage, near_edge, xi, 0.3, &next));
  EXPECT_GT(next.x, stage.limits().max.x);
  EXPECT_TRUE(predictedPoseAllowed(stage, near_edge, -xi, 0.3, &next));
  EXPECT_TRUE(predictedPoseAllowed(stage, near_edge, xi, 0.05, &next));  // 0.5 um: still inside
}

}  // namespace
}  // namespace semvs
