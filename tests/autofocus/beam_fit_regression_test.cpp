// The beam measured on the simulated SEM: measureBeam's alpha within 10 % of the simulator's on two scenes
// whose apertures differ by 2x (5000x, gold texture, scan speed 2), starting from the true focus; and within
// 2 % where the DOF is large (500x and 1500x at 7 mm), the span then widened until the ends are blurred.
#include "semvs/autofocus/beam_fit.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <cstdio>

namespace semvs {
namespace {

BeamFitResult measureOn(double aperture, double* truth) {
  Scene scene = loadScene(test::dataPath("scenes/gold_5000x.yaml"));
  scene.sem.aperture = aperture;
  Simulation sim = makeSimulation(scene);
  *truth = beamModelFromSettings(scene.sem).alpha;
  return measureBeam(*sim.sem, scene.sem.working_distance);
}

void expectWithinTenPercent(double aperture) {
  double truth = 0;
  const BeamFitResult r = measureOn(aperture, &truth);
  ASSERT_TRUE(r.ok) << r.message;
  std::printf("aperture %.0f um: alpha %.4g +- %.2g rad, simulator %.4g rad (%+.1f %%), focus %+.2f um; %s\n",
              aperture * 1e6, r.alpha, r.alpha_std, truth, 100 * (r.alpha / truth - 1),
              (r.focus - 5e-3) * 1e6, r.message.c_str());
  for (size_t i = 0; i < r.working_distance.size(); ++i)
    std::printf("  wd %+.1f um: dvar %.4f px^2\n", (r.working_distance[i] - 5e-3) * 1e6,
                r.variance_difference[i]);
  EXPECT_NEAR(r.alpha, truth, 0.1 * truth);
}

// The default scene's sample (gold at 1000x) at another magnification and working distance: the 50 um span
// blurs its ends to a PSF sigma of 0.25 px at 500x and 0.38 px at 1500x, 7 mm (alpha read 13.6 % and 7 % low
// from it).
void expectWithinTwoPercentAtLargeDof(double magnification, double px_per_m_per_mag,
                                      double working_distance) {
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  scene.sem.magnification = magnification;
  scene.sem.px_per_m_per_mag = px_per_m_per_mag;
  scene.sem.working_distance = working_distance;
  scene.stage.initial_pose = StagePose();
  Simulation sim = makeSimulation(scene);
  const double truth = beamModelFromSettings(scene.sem).alpha;
  const BeamFitResult r = measureBeam(*sim.sem, working_distance);
  ASSERT_TRUE(r.ok) << r.message;
  std::printf("%.0fx, %.0f mm: alpha %.4g +- %.2g rad, simulator %.4g rad (%+.1f %%); %s\n", magnification,
              working_distance * 1e3, r.alpha, r.alpha_std, truth, 100 * (r.alpha / truth - 1),
              r.message.c_str());
  EXPECT_NE(r.message.find("span widened"), std::string::npos) << r.message;
  EXPECT_NEAR(r.alpha, truth, 0.02 * truth);
}

TEST(BeamFitRegression, AlphaWithinTwoPercentAt500xWhereTheSpanWidens) {
  expectWithinTwoPercentAtLargeDof(500, 8970, 5e-3);
}

TEST(BeamFitRegression, AlphaWithinTwoPercentAt1500xAnd7mmWhereTheSpanWidens) {
  expectWithinTwoPercentAtLargeDof(1500, 6000, 7e-3);
}

TEST(BeamFitRegression, AlphaWithinTenPercentAtAperture30um) {
  expectWithinTenPercent(30e-6);
}

TEST(BeamFitRegression, AlphaWithinTenPercentAtAperture60um) {
  expectWithinTenPercent(60e-6);
}

}  // namespace
}  // namespace semvs
