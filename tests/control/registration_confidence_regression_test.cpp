// Registration confidence in the closed loop: at 5000x, starts whose desired view is outside the 22.8 um
// field end as "registration failed" with the stage not moved and no limit violation (the registration used
// to lock onto false matches and the loop drove the stage into its rx, ry, rz limits); true matches at 1000x
// pass the gates.
#include "registration_scenario.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>

namespace semvs {
namespace {

TEST(RegistrationConfidence, DesiredViewOutsideTheFieldStopsAsRegistrationFailedWithTheStageNotMoved) {
  Scene scene = test::outOfFieldScene();
  // Not the starts the threshold was read from (seed 77). Start 7's false match has a correlation peak of
  // 0.151, above the plain peak gate of 0.15: without the confidence it moved the stage.
  std::mt19937 gen(78);
  HybridServoOptions options;
  const test::ScenarioDesiredView desired = test::acquireScenarioDesired(scene, options);
  for (int k = 0; k < 12; ++k) {
    const StagePose start = test::outOfFieldStart(scene.stage.desired_pose, gen);
    scene.stage.initial_pose = start;
    std::vector<ServoIteration> history;
    const test::ScenarioResult r = test::runScenario(
        scene, options, desired, [&](Simulation&, const ServoIteration& it) { history.push_back(it); });
    const StagePose d = scene.stage.desired_pose;
    const StagePose moved{d.x + r.stage_error.x - start.x,
                          d.y + r.stage_error.y - start.y,
                          d.z + r.stage_error.z - start.z,
                          d.rx_deg + r.stage_error.rx_deg - start.rx_deg,
                          d.ry_deg + r.stage_error.ry_deg - start.ry_deg,
                          d.rz_deg + r.stage_error.rz_deg - start.rz_deg};
    std::printf("start %d: %s; %zu iterations, %d moves; stage moved by %s\n", k, r.summary.brief().c_str(),
                history.size(), r.summary.registration_moves, moved.toString().c_str());
    SCOPED_TRACE(testing::Message() << "start " << k);
    EXPECT_EQ(r.summary.stop_reason, StopReason::kRegistrationFailed);
    EXPECT_EQ(r.summary.registration_moves, 0);
    EXPECT_LE(std::abs(moved.x), 1e-9);  // the stage's resolution: 1 nm, 1 urad
    EXPECT_LE(std::abs(moved.y), 1e-9);
    EXPECT_LE(std::abs(moved.z), 1e-9);
    EXPECT_LE(std::abs(moved.rx_deg), rad2deg(1e-6));
    EXPECT_LE(std::abs(moved.ry_deg), rad2deg(1e-6));
    EXPECT_LE(std::abs(moved.rz_deg), rad2deg(1e-6));
    EXPECT_EQ(r.summary.stage_limit_violations + r.stage_interventions, 0);
    EXPECT_EQ(r.summary.limit_interventions, 0);
  }
}

TEST(RegistrationConfidence, TrueMatchesAt1000xPassTheGates) {
  const HybridServoOptions defaults;
  const Scene base = loadScene(test::dataPath("scenes/default.yaml"));
  for (const char* name : {"gold", "solvay", "low_contrast"}) {
    const test::BankTexture& t = test::bankTexture(name);
    if (t.external && !std::filesystem::exists(t.path)) continue;
    const Scene scene = test::withBankTexture(base, name);
    std::mt19937 gen(2025);
    const test::ScenarioDesiredView desired =
        test::acquireScenarioDesired(scene, test::registrationOptions());
    for (int k = 0; k < 2; ++k) {
      const test::Confidence c =
          test::firstRegistration(scene, test::randomStart(scene.stage.desired_pose, gen), desired);
      std::printf("%s start %d: psr %.2f, second peak %.3f, home %d\n", name, k, c.psr, c.second_peak,
                  c.moved_home);
      EXPECT_TRUE(c.moved_home) << name << " start " << k;
      EXPECT_GE(c.psr, defaults.min_registration_psr) << name << " start " << k;
      EXPECT_LE(c.second_peak, defaults.max_registration_second_peak) << name << " start " << k;
    }
  }
}

TEST(RegistrationConfidence, OptionsAreChecked) {
  HybridServoOptions o;
  o.max_registration_second_peak = 0;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("max_registration_second_peak"), std::string::npos);
  o = {};
  o.min_registration_psr = -1;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("min_registration_psr"), std::string::npos);
}

}  // namespace
}  // namespace semvs
