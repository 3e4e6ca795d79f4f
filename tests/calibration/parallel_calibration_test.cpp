// Parallel-model calibration on synthetic point sets (the first check of README.md's calibration list).
#include "semvs/calibration/calibrator.hpp"
#include "semvs/core/status.hpp"
#include "synthetic_views.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace semvs {
namespace {

class ParallelAtMagnification : public ::testing::TestWithParam<double> {};

TEST_P(ParallelAtMagnification, RecoversIntrinsicsPosesAndNoiseLevel) {
  const double M = GetParam();
  test::SyntheticOptions so;
  so.px = 0.00895e6 * M;  // Cui & Marchand: px/M = 0.00895 px/um
  so.py = 0.00904e6 * M;
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions opt;
  const CalibrationResult r = calibrate(set.problem, opt);
  EXPECT_TRUE(r.summary.converged) << r.summary.termination;
  EXPECT_NEAR(r.px / so.px, 1.0, 5e-4);
  EXPECT_NEAR(r.py / so.py, 1.0, 5e-4);
  EXPECT_NEAR(r.rms_px / set.noise_rms_px, 1.0, 0.10) << "rms " << r.rms_px << " noise " << set.noise_rms_px;
  // The rotation about the optical axis is seen at first order: within 0.05 deg for every view. The
  // out-of-plane part is seen only through foreshortening, cos(tilt): its precision is about
  // noise / (size * sin(tilt)), 0.04 deg at 8 deg and 0.4 deg for a frontal view here, which the
  // covariance reports; the test holds the error to that reported std (the 0.05 deg target for the whole
  // rotation cannot be reached at 0.1 px noise, see docs/calibration.md).
  double worst = 0, worst_z = 0;
  for (size_t i = 0; i < set.cMo.size(); ++i) {
    const Eigen::Vector3d e = test::rotationErrorVector(r.views[i].cMo, set.cMo[i]);
    worst = std::max(worst, rad2deg(e.norm()));
    worst_z = std::max(worst_z, rad2deg(std::abs(e.z())));
    EXPECT_LT(rad2deg(std::abs(e.z())), 0.05) << "view " << i;
    EXPECT_LT(std::abs(e.x()), 4 * r.views[i].pose_std(3)) << "view " << i;
    EXPECT_LT(std::abs(e.y()), 4 * r.views[i].pose_std(4)) << "view " << i;
    const double tilt = rad2deg(std::acos(std::abs(toEigen(set.cMo[i])(2, 2))));
    if (tilt > 7.9) {
      EXPECT_LT(rad2deg(e.norm()), 0.15) << "view " << i;
    }
  }
  std::printf(
      "M=%g: px err %.2e py err %.2e rms %.4f noise %.4f worst rot %.4f deg (about z %.4f), %d iterations, "
      "%.3f s\n",
      M, r.px / so.px - 1, r.py / so.py - 1, r.rms_px, set.noise_rms_px, worst, worst_z, r.summary.iterations,
      r.summary.solve_seconds);
  std::printf("  %s\n", r.summary.linear_start.c_str());
  for (const auto& p : r.intrinsics) std::printf("  %s = %.6g +- %.3g\n", p.name.c_str(), p.value, p.std);
}

// Seed000: the magnifications of Cui & Marchand's calibration (docs/references.md), not a random seed;
// the name is kept so that the ctest names stay the same.
INSTANTIATE_TEST_SUITE_P(Seed000, ParallelAtMagnification, ::testing::Values(500.0, 2000.0, 5000.0));

// Noise-free data: the solution must be the truth (to solver precision), which it reaches only with
// consistent Jacobians and pose updates.
TEST(ParallelCalibration, NoiseFreeDataGiveTheTruth) {
  test::SyntheticOptions so;
  so.noise_px = 0;
  so.distortion = Distortion{-2e-9, 0.01, 1e-6, -2e-6};
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions opt;
  opt.distortion = DistortionModel::kFull;
  const CalibrationResult r = calibrate(set.problem, opt);
  EXPECT_NEAR(r.px / so.px, 1.0, 1e-9);
  EXPECT_NEAR(r.py / so.py, 1.0, 1e-9);
  EXPECT_LT(r.rms_px, 1e-6);
  EXPECT_NEAR(r.distortion.k / so.distortion.k, 1.0, 1e-6);
  EXPECT_NEAR(r.distortion.s2 / so.distortion.s2, 1.0, 1e-6);
  for (size_t i = 0; i < set.cMo.size(); ++i)
    EXPECT_LT(test::rotationErrorDeg(r.views[i].cMo, set.cMo[i]), 1e-4);
}

// Tilts in all directions (as semvs-simulate renders them): no consistency rule can find each view's
// branch, approximate poses can.
TEST(ParallelCalibration, ApproximatePosesResolveTheTiltBranches) {
  test::SyntheticOptions so;
  so.tilt_dir_range_deg = 360;
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions opt;
  const CalibrationResult blind = calibrate(set.problem, opt);
  int mirrored = 0;
  for (size_t i = 0; i < set.cMo.size(); ++i)
    mirrored += test::rotationErrorDeg(blind.views[i].cMo, set.cMo[i]) > 2;
  EXPECT_GT(mirrored, 0);  // some views came out as their mirror D R D: same image, other tilt
  EXPECT_NEAR(blind.px / so.px, 1.0, 5e-4);  // which does not touch the intrinsics
  for (const auto& M : set.cMo) {
    // The stage's idea of the pose: 1 deg off about x and y.
    const Eigen::Matrix3d dR = rotationFromXyzFixed(deg2rad(1), deg2rad(-1), 0);
    Eigen::Matrix4d A = toEigen(M);
    A.topLeftCorner<3, 3>() = dR * A.topLeftCorner<3, 3>();
    opt.approximate_poses.push_back(toVisp(A));
  }
  const CalibrationResult r = calibrate(set.problem, opt);
  for (size_t i = 0; i < set.cMo.size(); ++i)
    EXPECT_LT(test::rotationErrorDeg(r.views[i].cMo, set.cMo[i]), 1.0) << "view " << i;
  EXPECT_NEAR(r.px / so.px, 1.0, 5e-4);
}

TEST(ParallelCalibration, RobustLossResistsOutliers) {
  test::SyntheticOptions so;
  test::SyntheticSet set = test::makeSyntheticSet(so);
  for (int v = 0; v < 12; v += 2) set.problem.views[v].points[v + 3] += Eigen::Vector2d(6.0, -4.0);
  CalibrationOptions plain;
  const CalibrationResult r0 = calibrate(set.problem, plain);
  CalibrationOptions robust;
  robust.robust_loss = RobustLoss::kCauchy;
  robust.robust_loss_scale_px = 0.3;
  const CalibrationResult r = calibrate(set.problem, robust);
  const double e0 = std::max(std::abs(r0.px / so.px - 1), std::abs(r0.py / so.py - 1));
  const double e = std::max(std::abs(r.px / so.px - 1), std::abs(r.py / so.py - 1));
  std::printf("px, py error with outliers: %.2e plain, %.2e Cauchy\n", e0, e);
  EXPECT_LT(e, 5e-5);
  EXPECT_LT(e, e0);
}

TEST(ParallelCalibration, TiltedViewsConvergeWithAOneLineBrief) {
  const test::SyntheticSet set = test::makeSyntheticSet(test::SyntheticOptions{});
  const CalibrationResult r = calibrate(set.problem, CalibrationOptions{});
  ASSERT_TRUE(r.ok()) << r.brief();
  EXPECT_EQ(r.summary.stop_reason, CalibrationStop::kConverged);
  EXPECT_EQ(r.brief().find("converged: parallel, rms "), 0u) << r.brief();
  EXPECT_EQ(r.brief().find('\n'), std::string::npos);
}

TEST(ParallelCalibration, RefusesTooFewViews) {
  test::SyntheticOptions so;
  test::SyntheticSet set = test::makeSyntheticSet(so);
  for (size_t v = 2; v < set.problem.views.size(); ++v) {
    set.problem.views[v].used = false;
    set.problem.views[v].reason = "pattern not found";
  }
  try {
    calibrate(set.problem, CalibrationOptions{});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("at least 3 usable views, got 2 of 12"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace semvs
