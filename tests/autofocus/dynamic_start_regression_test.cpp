// The dynamic autofocus' start on the texture bank (dynamic_autofocus.hpp, calibration_widen_dof): gold shows
// its curvature within 0.25 DOF and is tracked from three start frames; a photograph is measured again at
// 1 DOF; a sample whose frames show no curvature within +-3 DOF (the low-contrast texture at scan speed 2)
// is refused with the working distance set back to the start; and on a 10 um/s sine no texture walks the
// working distance away (before, the faint ones ended 0.4 to 1.4 mm off), nor does a start 1.75 DOF below
// the focus on gold (the lock test). On the simulated SEM at 1000x.
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/focus_error_stats.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "sim_fixture.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

namespace semvs {
namespace {

struct StartRun {
  DynamicResult result;
  double theta0 = 0, dof = 0, final_error = 0, max_abs_error = 0, scanned_std = 0;
  double amplitude = 0;  // the sine's stroke from its mean, metres
};

StartRun runOn(const std::string& texture, const std::string& motion, int frames, uint64_t seed = 3,
               double start_dof = 0, int lock_window = improvedOptions().lock_window) {
  const test::BankTexture& t = test::bankTexture(texture);
  Scene scene = test::withBankTexture(test::autofocusScene(1000, {}, seed), texture);
  Simulation sim = makeSimulation(scene, loadRasterTexture(t.path, t.pixel_size));
  StartRun run;
  run.dof = sim.scene.sem.depthOfField();
  if (start_dof != 0) {
    EXPECT_TRUE(sim.sem->setWorkingDistance(sim.sem->sampleFocusDistance(0) + start_dof * run.dof));
  }
  run.theta0 = sim.sem->workingDistance();
  const SampleMotion m = parseSampleMotion(motion);
  MovingSampleMicroscope microscope(*sim.sem, *sim.stage, m, sim.clock);
  DynamicAutofocusOptions options = improvedOptions();
  options.scale.depth_of_field = run.dof;
  options.lock_window = lock_window;
  FocusErrorStats scanned(run.dof);
  auto hook = [&](const Frame& f, const FocusSample&) {
    const double e = f.working_distance - sim.sem->sampleFocusDistance(0.5 * (f.scan_start + f.timestamp));
    scanned.add(e);
    run.max_abs_error = std::max(run.max_abs_error, std::abs(e));
  };
  DynamicRunOptions r;
  r.frames = frames;
  run.result = runDynamicAutofocus(microscope, options, r, hook);
  run.final_error = sim.sem->workingDistance() - sim.sem->sampleFocusDistance(sim.clock->now());
  run.scanned_std = scanned.stddev();
  std::printf("  %-14s %-40s: %s; scanned std %.2f um, max |e| %.1f um, final %+.1f um, %d re-acquired\n",
              texture.c_str(), motion.c_str(), run.result.summary.summary().c_str(), 1e6 * run.scanned_std,
              1e6 * run.max_abs_error, 1e6 * run.final_error, run.result.reacquisitions);
  return run;
}

bool available(const std::string& texture) {
  const test::BankTexture& t = test::bankTexture(texture);
  return !t.external || std::filesystem::exists(t.path);
}

TEST(DynamicStart, GoldShowsItsCurvatureWithinAQuarterDofAndIsNeverScannedFurtherOut) {
  const StartRun run = runOn("gold", "sine:axis=z,max_speed=10e-6,period=20", 40);
  EXPECT_EQ(run.result.summary.stop, AutofocusStop::kFinished);
  // No frame of the run is set more than a quarter DOF (plus the tracking) from the focus.
  EXPECT_LT(run.max_abs_error, 0.5 * run.dof);
}

TEST(DynamicStart, APhotographIsMeasuredAgainAtOneDofAndThenTrackedInsideTheDof) {
  if (!available("solvay")) GTEST_SKIP() << "Solvay: its file is missing (package visp-images-data)";
  const StartRun run = runOn("solvay", "sine:axis=z,max_speed=10e-6,period=20", 200);
  EXPECT_EQ(run.result.summary.stop, AutofocusStop::kFinished);
  const auto& trace = run.result.summary.trace;
  ASSERT_GE(trace.size(), 5u);
  const double um = 1e-6;  // the working distance's setting is exact in the simulator; 1 um is a margin
  for (int i : {1, 2}) EXPECT_NEAR(std::abs(trace[i].working_distance - run.theta0), 0.25 * run.dof, um);
  for (int i : {3, 4}) EXPECT_NEAR(std::abs(trace[i].working_distance - run.theta0), run.dof, um);
  // Not widened to 3 DOF: the sixth and seventh frames are a tracking pair, not the start's last step.
  for (int i : {5, 6}) EXPECT_LT(std::abs(trace[i].working_distance - run.theta0), 2 * run.dof);
  EXPECT_LT(std::abs(run.final_error), 0.5 * run.dof);
}

TEST(DynamicStart, ALowContrastSampleIsRefusedAfterSevenFramesWithTheWorkingDistanceBackAtTheStart) {
  const StartRun run = runOn("low_contrast", "sine:axis=z,max_speed=10e-6,period=20", 200);
  const AutofocusResult& r = run.result.summary;
  EXPECT_EQ(r.stop, AutofocusStop::kNoFocusSignal) << r.summary();
  EXPECT_FALSE(r.status.isOk());
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.frames_used, 7);
  EXPECT_TRUE(r.restored);
  EXPECT_DOUBLE_EQ(r.working_distance, run.theta0);
  EXPECT_NE(r.summary().find("no sharpness curvature above the noise within +-3 DOF"), std::string::npos);
}

// Walking away: ending further from the focus than holding the start would (the sine's stroke, 32 um) plus
// 2 DOF. Before the widened start, low contrast ended 0.4 to 1.4 mm off and sparse 96 um (scanned std).
TEST(DynamicStart, NoTextureWalksTheWorkingDistanceAwayOnA10umPerSecondSine) {
  const double stroke = 10e-6 * 20 / M_PI;
  for (const test::BankTexture& t : test::textureBank()) {
    if (!available(t.name)) continue;
    SCOPED_TRACE(t.name);
    for (uint64_t seed : {3, 4}) {
      const StartRun run = runOn(t.name, "sine:axis=z,max_speed=10e-6,period=20", 200, seed);
      if (run.result.summary.stop == AutofocusStop::kNoFocusSignal) {
        EXPECT_DOUBLE_EQ(run.result.summary.working_distance, run.theta0);
        continue;
      }
      EXPECT_EQ(run.result.summary.stop, AutofocusStop::kFinished);
      EXPECT_LT(std::abs(run.final_error), stroke + 2 * run.dof) << "seed " << seed;
    }
  }
}

// From 3 DOF below the focus the approach reads as a motion; the lock test catches the estimate leaving
// the peak and measures the start again (within 2.4 um at the end over seeds 1 to 5). Without it the same
// runs end 2.5 to 2.8 mm off.
TEST(DynamicStart, AStartThreeDofBelowFocusOnGoldIsCaughtByTheLockTestAndDoesNotWalkAway) {
  const double stroke = 10e-6 * 20 / M_PI;
  const StartRun run = runOn("gold", "sine:axis=z,max_speed=10e-6,period=20", 200, 1, -3.0);
  EXPECT_EQ(run.result.summary.stop, AutofocusStop::kFinished);
  EXPECT_GE(run.result.reacquisitions, 1);
  EXPECT_LT(std::abs(run.final_error), stroke + 2 * run.dof);
  const StartRun unlocked = runOn("gold", "sine:axis=z,max_speed=10e-6,period=20", 200, 1, -3.0, 0);
  EXPECT_GT(std::abs(unlocked.final_error), 10 * run.dof) << "the case no longer needs the lock test";
}

TEST(DynamicStart, WideningStepsThatDoNotGrowOrTooManyAreRefusedNamingTheField) {
  DynamicAutofocusOptions o = improvedOptions();
  o.calibration_widen_dof = {1.0, 0.5};
  EXPECT_THROW(o.validate(), Error);
  o.calibration_widen_dof = {0.2};  // not beyond calibration_step_dof (0.25)
  EXPECT_THROW(o.validate(), Error);
  o.calibration_widen_dof = {0.5, 1, 2, 3};
  EXPECT_THROW(o.validate(), Error);
  o.calibration_widen_dof = {1, 3};
  o.max_width_dof = 2;
  EXPECT_THROW(o.validate(), Error);
  o = improvedOptions();
  o.lock_window = 65;
  EXPECT_THROW(o.validate(), Error);
  o = improvedOptions();
  o.lock_pairs = 0;
  EXPECT_THROW(o.validate(), Error);
}

}  // namespace
}  // namespace semvs
