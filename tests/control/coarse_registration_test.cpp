// Coarse registration on simulated SEM images of the default scene's sample: known in-plane rotations and
// shifts of the sample, as far as the servo's test starts go (+-30 um, +-10 deg, with tilt and defocus
// changes).
#include "semvs/control/coarse_registration.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

TEST(CoarseRegistration, RecoversInPlaneRotationAndShift) {
  const Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  Simulation sim = makeSimulation(scene);
  const double px = scene.sem.pxPerMetre();
  const double u0 = sim.sem->u0(), v0 = sim.sem->v0();
  // Desired: the sample tilted 5 deg about x (the default scene's desired pose).
  const vpHomogeneousMatrix cMs_d = sim.cMf * vpHomogeneousMatrix(0, 0, 0, vpMath::rad(5), 0, 0);
  cv::Mat desired;
  sim.sem->renderNoiseFree(cMs_d, &desired);
  struct Case {
    double tx, ty, angle_deg;
  };
  for (const Case c : {Case{0, 0, 0}, Case{12e-6, -8e-6, 4}, Case{-28e-6, 25e-6, -9.5},
                       Case{29e-6, 29e-6, 9.8}, Case{-20e-6, -29e-6, 6}, Case{5e-6, 0, -10}}) {
    // The current view: the desired sample moved in the SEM frame by a rotation about the beam axis and a
    // shift, so that mapping current -> desired is the inverse motion.
    vpHomogeneousMatrix D;
    D.buildFrom(c.tx, c.ty, 0, 0, 0, vpMath::rad(c.angle_deg));
    cv::Mat current;
    sim.sem->renderNoiseFree(D * cMs_d, &current);
    const CoarseRegistration r = registerCoarse(current, desired, u0, v0);
    // Expected: p_d = R(-a) (p_c - t) about the axis: angle -a, shift -R(-a) t.
    const double a = -vpMath::rad(c.angle_deg);
    const double eu = -(std::cos(a) * c.tx - std::sin(a) * c.ty) * px;
    const double ev = -(std::sin(a) * c.tx + std::cos(a) * c.ty) * px;
    SCOPED_TRACE(testing::Message() << c.tx << " " << c.ty << " " << c.angle_deg);
    std::printf("case %g %g %g: angle %.3f (exp %.3f) du %.2f (exp %.2f) dv %.2f (exp %.2f) response %.3f\n",
                c.tx, c.ty, c.angle_deg, vpMath::deg(r.angle_rad), vpMath::deg(a), r.du, eu, r.dv, ev,
                r.response);
    EXPECT_NEAR(vpMath::deg(r.angle_rad), vpMath::deg(a), 0.3);
    EXPECT_NEAR(r.du, eu, 3.0);
    EXPECT_NEAR(r.dv, ev, 3.0);
    EXPECT_GT(r.response, 0.3);
  }
}

TEST(CoarseRegistration, UnrelatedImagesGiveALowPeak) {
  const Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  Simulation sim = makeSimulation(scene);
  cv::Mat a, b;
  sim.sem->renderNoiseFree(sim.cMf, &a);
  // Turned by 90 deg, far outside the searched +-12 deg: the same kind of texture, but no match.
  sim.sem->renderNoiseFree(vpHomogeneousMatrix(0, 0, 0, 0, 0, vpMath::rad(90)) * sim.cMf, &b);
  EXPECT_LT(registerCoarse(a, b, sim.sem->u0(), sim.sem->v0()).response, 0.15);
}

// White noise, smoothed over ~1 px (as a band-passed SEM frame), 512 x 384, grey 128 +- 40.
cv::Mat noiseImage(uint64_t seed) {
  cv::Mat n(384, 512, CV_32F);
  cv::RNG rng(seed);
  rng.fill(n, cv::RNG::NORMAL, 0, 40);
  cv::GaussianBlur(n, n, cv::Size(0, 0), 1.5);
  return n + 128;
}

TEST(CoarseRegistrationConfidence, ANoiseImageAndItsShiftedCopyMatchWithAHighPeakToSidelobeRatio) {
  const cv::Mat a = noiseImage(1);
  // The desired view is the current one moved by (+24, -16) px: a warp of the same noise.
  const cv::Mat M = (cv::Mat_<double>(2, 3) << 1, 0, 24, 0, 1, -16);
  cv::Mat b;
  cv::warpAffine(a, b, M, a.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  const CoarseRegistration r = registerCoarse(a, b, 255.5, 191.5);
  std::printf("shifted copy: du %.2f dv %.2f angle %.3f deg, psr %.1f, second peak %.3f\n", r.du, r.dv,
              vpMath::deg(r.angle_rad), r.peak_to_sidelobe, r.second_peak_ratio);
  EXPECT_NEAR(r.du, 24, 1.0);
  EXPECT_NEAR(r.dv, -16, 1.0);
  EXPECT_GT(r.peak_to_sidelobe, 20);
  EXPECT_LT(r.second_peak_ratio, 0.5);
}

TEST(CoarseRegistrationConfidence, TwoUnrelatedNoiseImagesGiveALowPeakToSidelobeRatio) {
  const CoarseRegistration r = registerCoarse(noiseImage(1), noiseImage(2), 255.5, 191.5);
  std::printf("unrelated: psr %.1f, second peak %.3f, response %.3f\n", r.peak_to_sidelobe,
              r.second_peak_ratio, r.response);
  // The best of ~25 x 12000 Gaussian sidelobe values is about 4.5 std above the mean.
  EXPECT_LT(r.peak_to_sidelobe, 6);
  EXPECT_GT(r.second_peak_ratio, 0.8);
}

TEST(CoarseRegistrationConfidence, APeriodicImageHasASecondPeakAsHighAsTheFirst) {
  // Vertical lines every 32 px (8 px on the searched level): shifts by a period match equally.
  cv::Mat a(384, 512, CV_32F);
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x)
      a.at<float>(y, x) = static_cast<float>(128 + 60 * std::sin(2 * M_PI * x / 32.0));
  const CoarseRegistration r = registerCoarse(a, a, 255.5, 191.5);
  std::printf("periodic: psr %.1f, second peak %.3f\n", r.peak_to_sidelobe, r.second_peak_ratio);
  EXPECT_GT(r.second_peak_ratio, 0.9);
}

TEST(CoarseRegistrationConfidence, PeakToSidelobeRatioOfASurfaceIsThePeakOverTheSidelobeStd) {
  // A unit-std noise surface with a peak of 30 at (5, 3); the exclusion square wraps around the border.
  cv::Mat s(64, 64, CV_32F);
  cv::RNG rng(3);
  rng.fill(s, cv::RNG::NORMAL, 0, 1);
  s.at<float>(3, 5) = 30;
  s.at<float>(63, 5) = 20;  // inside the wrapped exclusion square: not a second peak
  double psr = 0, second = 0;
  correlationPeakConfidence(s, {5, 3}, 4, &psr, &second);
  EXPECT_NEAR(psr, 30, 1.5);
  EXPECT_LT(second, 5.0 / 30);
  s.at<float>(40, 40) = 27;  // a second peak outside it
  correlationPeakConfidence(s, {5, 3}, 4, &psr, &second);
  EXPECT_NEAR(second, 0.9, 1e-6);
}

TEST(CoarseRegistration, OptionsAreChecked) {
  CoarseRegistrationOptions o;
  o.angle_step_deg = 0;
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.level = 9;
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.sidelobe_exclusion = 0;
  EXPECT_THROW(o.validate(), Error);
  EXPECT_THROW(registerCoarse(cv::Mat(10, 10, CV_8U), cv::Mat(12, 10, CV_8U), 5, 5), Error);
}

}  // namespace
}  // namespace semvs
