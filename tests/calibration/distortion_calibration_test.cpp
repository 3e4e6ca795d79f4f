// Distortion recovery: with ten times the distortion Cui & Marchand measured (docs/references.md), the full
// model recovers each term within 10 % and brings the rms down to the noise; without distortion, no term is
// reported significant.
#include "semvs/calibration/calibrator.hpp"
#include "semvs/calibration/model_selection.hpp"
#include "synthetic_views.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace semvs {
namespace {

test::SyntheticOptions seedLike(double M) {
  test::SyntheticOptions so;
  so.px = 0.00895e6 * M;
  so.py = 0.00904e6 * M;
  so.fill = 0.8;
  return so;
}

struct Case {
  double M;
  Distortion d;  // ten times Cui & Marchand's table at that magnification (k, gamma, s1, s2)
};

class TenTimesSeedDistortion : public ::testing::TestWithParam<Case> {};

TEST_P(TenTimesSeedDistortion, FullModelRecoversEachTerm) {
  test::SyntheticOptions so = seedLike(GetParam().M);
  so.distortion = GetParam().d;
  const test::SyntheticSet set = test::makeSyntheticSet(so);

  // Without distortion the model is wrong for these data; only its rms is of interest (no covariance, so no
  // determinacy check: the unmodelled skew is mimicked by a common tilt, which leaves px, py undetermined).
  CalibrationOptions none;
  none.compute_covariance = false;
  const CalibrationResult r0 = calibrate(set.problem, none);
  CalibrationOptions full;
  full.distortion = DistortionModel::kFull;
  const CalibrationResult r = calibrate(set.problem, full);
  std::printf("M=%g: rms without distortion %.4f, with full %.4f, noise %.4f\n", GetParam().M, r0.rms_px,
              r.rms_px, set.noise_rms_px);
  const Eigen::Vector4d truth = so.distortion.toVector();
  ASSERT_EQ(r.distortion_terms.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const ParameterEstimate& p = r.distortion_terms[i];
    std::printf("  %s = %.4g (truth %.4g) +- %.2g %s\n", p.name.c_str(), p.value, truth(i), p.std,
                p.significant ? "significant" : "");
    EXPECT_NEAR(p.value / truth(i), 1.0, 0.10) << p.name;
    EXPECT_TRUE(p.significant) << p.name;
  }
  EXPECT_NEAR(r.rms_px / set.noise_rms_px, 1.0, 0.10);
  EXPECT_GT(r0.rms_px, 1.5 * r.rms_px);  // the distortion is visible to a model without it
  EXPECT_NEAR(r.px / so.px, 1.0, 5e-4);
  EXPECT_NEAR(r.py / so.py, 1.0, 5e-4);
}

// Cui & Marchand's measured distortion at 500x: k = -5.65e-9, gamma = 0.0024, s1 = 8.64e-7, s2 = 7.19e-7; at
// 2000x: -3.67e-10, 0.0033, -1.28e-7, 2.79e-7; at 5000x: -1.15e-10, 0.0061, -2.87e-7, 9.68e-7. Ten times
// those. (The test names keep Seed000 and TenTimesSeed: that paper's distortion, not a random seed.)
INSTANTIATE_TEST_SUITE_P(Seed000, TenTimesSeedDistortion,
                         ::testing::Values(Case{500, Distortion{-5.65e-8, 0.024, 8.64e-6, 7.19e-6}},
                                           Case{2000, Distortion{-3.67e-9, 0.033, -1.28e-6, 2.79e-6}},
                                           Case{5000, Distortion{-1.15e-9, 0.061, -2.87e-6, 9.68e-6}}));

TEST(RadialDistortion, RecoversK) {
  test::SyntheticOptions so = seedLike(2000);
  so.distortion.k = -3.67e-9;
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions opt;
  opt.distortion = DistortionModel::kRadial;
  const CalibrationResult r = calibrate(set.problem, opt);
  ASSERT_EQ(r.distortion_terms.size(), 1u);
  EXPECT_NEAR(r.distortion.k / so.distortion.k, 1.0, 0.10);
  EXPECT_EQ(r.distortion.skew, 0.0);
  EXPECT_EQ(r.distortion.s1, 0.0);
  EXPECT_NEAR(r.rms_px / set.noise_rms_px, 1.0, 0.10);
}

TEST(NoDistortion, AutoReportsNoSignificantTerm) {
  for (double M : {500.0, 2000.0, 5000.0}) {
    test::SyntheticOptions so = seedLike(M);
    so.seed = 11 + static_cast<unsigned>(M);
    const test::SyntheticSet set = test::makeSyntheticSet(so);
    CalibrationOptions opt;
    opt.distortion = DistortionModel::kFull;
    const ModelComparison c = compareModels(set.problem, opt);
    EXPECT_EQ(c.chosen, CameraModelKind::kParallel) << c.reason;
    for (const auto& p : c.chosenResult().distortion_terms) {
      std::printf("M=%g: %s = %.3g +- %.2g\n", M, p.name.c_str(), p.value, p.std);
      EXPECT_FALSE(p.significant) << "M=" << M << " " << p.name << " = " << p.value << " +- " << p.std;
    }
  }
}

}  // namespace
}  // namespace semvs
