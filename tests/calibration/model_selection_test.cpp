// Model selection: perspective data at low magnification -> perspective; parallel data at 1000x
// and above -> parallel. Also the perspective calibration on synthetic data and its degenerate case.
#include "semvs/calibration/model_selection.hpp"
#include "semvs/calibration/calibrator.hpp"
#include "semvs/core/status.hpp"
#include "synthetic_views.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace semvs {
namespace {

// A perspective SEM image at magnification M seen from 20 mm: px = (px per metre on the sample) * depth.
test::SyntheticOptions perspectiveAt(double M) {
  test::SyntheticOptions so;
  so.parallel = false;
  so.depth = 0.02;
  so.px = 0.00895e6 * M * so.depth;
  so.py = 0.00904e6 * M * so.depth;
  so.u0 = 520.3;
  so.v0 = 377.9;
  so.fill = 0.8;
  so.max_tilt_deg = 8;
  return so;
}

TEST(PerspectiveCalibration, RecoversLowMagnificationCamera) {
  const test::SyntheticOptions so = perspectiveAt(50);
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions opt;
  opt.model = CameraModelKind::kPerspective;
  const CalibrationResult r = calibrate(set.problem, opt);
  std::printf(
      "perspective 50x: px %.2e py %.2e u0 %.3f v0 %.3f (truth %.3f %.3f), rms %.4f noise %.4f\n  %s\n",
      r.px / so.px - 1, r.py / so.py - 1, r.u0, r.v0, so.u0, so.v0, r.rms_px, set.noise_rms_px,
      r.summary.linear_start.c_str());
  EXPECT_NEAR(r.px / so.px, 1.0, 5 * r.relativeStd("px"));
  EXPECT_NEAR(r.py / so.py, 1.0, 5 * r.relativeStd("py"));
  EXPECT_LT(r.relativeStd("px"), 0.02);  // 1.0 % here: 8 deg tilts at 11 % field of view over depth
  EXPECT_NEAR(r.u0, so.u0, 5 * r.find("u0")->std);
  EXPECT_NEAR(r.v0, so.v0, 5 * r.find("v0")->std);
  EXPECT_NEAR(r.rms_px / set.noise_rms_px, 1.0, 0.10);
  for (size_t i = 0; i < set.cMo.size(); ++i) {
    const Eigen::Vector3d e = test::rotationErrorVector(r.views[i].cMo, set.cMo[i]);
    for (int a = 0; a < 3; ++a) EXPECT_LT(std::abs(e(a)), 4 * r.views[i].pose_std(3 + a)) << "view " << i;
    EXPECT_LT(rad2deg(std::abs(e.z())), 0.05) << "view " << i;
  }
}

TEST(PerspectiveCalibration, AllFrontalViewsStopAsDegenerateViewsWithoutThrowing) {
  test::SyntheticOptions so = perspectiveAt(50);
  so.max_tilt_deg = 0;
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions opt;
  opt.model = CameraModelKind::kPerspective;
  const CalibrationResult r = calibrate(set.problem, opt);
  EXPECT_FALSE(r.ok()) << "frontal views calibrated a perspective camera: " << r.brief();
  EXPECT_EQ(r.summary.stop_reason, CalibrationStop::kDegenerateViews);
  EXPECT_NE(r.brief().find("degenerate views"), std::string::npos) << r.brief();
}

TEST(ModelSelection, LowMagnificationPerspectiveDataGivesPerspective) {
  for (double M : {30.0, 50.0, 100.0}) {
    const test::SyntheticOptions so = perspectiveAt(M);
    const test::SyntheticSet set = test::makeSyntheticSet(so);
    const ModelComparison c = compareModels(set.problem, CalibrationOptions{});
    std::printf("%gx perspective data: %s\n", M, c.reason.c_str());
    EXPECT_EQ(c.chosen, CameraModelKind::kPerspective) << M << "x: " << c.reason;
    EXPECT_GT(c.parallel.rms_px, 2 * c.perspective.rms_px);
  }
}

TEST(ModelSelection, HighMagnificationParallelDataGivesParallel) {
  for (double M : {1000.0, 2000.0, 5000.0, 10000.0}) {
    test::SyntheticOptions so;
    so.px = 0.00895e6 * M;
    so.py = 0.00904e6 * M;
    so.seed = 3 + static_cast<unsigned>(M);
    const test::SyntheticSet set = test::makeSyntheticSet(so);
    const ModelComparison c = compareModels(set.problem, CalibrationOptions{});
    std::printf("%gx parallel data: %s\n", M, c.reason.c_str());
    EXPECT_EQ(c.chosen, CameraModelKind::kParallel) << M << "x: " << c.reason;
    EXPECT_NEAR(c.parallel.px / so.px, 1.0, 5e-4);
  }
}

}  // namespace
}  // namespace semvs
