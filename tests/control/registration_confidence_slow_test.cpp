// The coarse registration's confidence on the servo's own frames, the distributions its thresholds come
// from (HybridServoOptions::min_registration_psr, max_registration_second_peak; docs/servo.md): true matches
// at 1000x, 10 seeded starts in the servo's test box on every bank texture, against starts at 5000x whose
// desired view is 25 .. 40 um away (outside the 22.8 um x 17.1 um field). A true match is a first estimate
// whose move brought the view home (the next estimate within 4 px and 0.3 deg); on the bank's two
// registration traps every first estimate must be refused.
#include "registration_scenario.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>

namespace semvs {
namespace {

TEST(RegistrationConfidenceSlow, TrueMatchesAreAboveTheThresholdAndViewsOutsideTheFieldBelow) {
  const HybridServoOptions defaults;
  const Scene base = loadScene(test::dataPath("scenes/default.yaml"));
  double true_min = 1e9, false_max = 0, true_second_max = 0;
  for (const test::BankTexture& t : test::textureBank()) {
    if (t.external && !std::filesystem::exists(t.path)) continue;
    const Scene scene = test::withBankTexture(base, t.name);
    std::mt19937 gen(2024);
    const test::ScenarioDesiredView desired =
        test::acquireScenarioDesired(scene, test::registrationOptions());
    for (int k = 0; k < 10; ++k) {
      const test::Confidence c =
          test::firstRegistration(scene, test::randomStart(scene.stage.desired_pose, gen), desired);
      std::printf("1000x %-14s start %d: psr %6.2f, second peak %.3f, move brought the view home: %s\n",
                  t.name.c_str(), k, c.psr, c.second_peak, c.moved_home ? "yes" : "no");
      const bool refused =
          c.psr < defaults.min_registration_psr || c.second_peak > defaults.max_registration_second_peak;
      // The bank's two registration traps (a periodic grating, large flat regions: data/textures/README.md)
      // must be refused on every start, even where the first peak happened to be the right one (smooth
      // regions: PSR 12 with a second peak at 0.8 of it, and a move that, by chance, went home).
      if (t.name == "grating" || t.name == "smooth_regions") {
        EXPECT_TRUE(refused) << t.name << " start " << k;
        continue;
      }
      if (c.moved_home && c.second_peak < defaults.max_registration_second_peak) {
        true_min = std::min(true_min, c.psr), true_second_max = std::max(true_second_max, c.second_peak);
        EXPECT_GE(c.psr, defaults.min_registration_psr) << t.name << " start " << k;
      }
      // A match the move did not confirm must not pass the gates.
      if (!c.moved_home) {
        EXPECT_TRUE(refused) << t.name << " start " << k;
      }
    }
  }
  const Scene far = test::outOfFieldScene();
  std::mt19937 gen(77);
  const test::ScenarioDesiredView far_desired =
      test::acquireScenarioDesired(far, test::registrationOptions());
  for (int k = 0; k < 20; ++k) {
    const test::Confidence c =
        test::firstRegistration(far, test::outOfFieldStart(far.stage.desired_pose, gen), far_desired);
    std::printf("5000x out of field start %d: psr %6.2f, second peak %.3f\n", k, c.psr, c.second_peak);
    false_max = std::max(false_max, c.psr);
    EXPECT_LT(c.psr, defaults.min_registration_psr) << "start " << k;
  }
  std::printf(
      "true matches: psr >= %.2f, second peak <= %.3f; outside the field: psr <= %.2f; threshold %.1f\n",
      true_min, true_second_max, false_max, defaults.min_registration_psr);
}

}  // namespace
}  // namespace semvs
