// The static fit and servo methods on every texture of the bank (data/textures/README.md) at its own pixel
// size: from the eleven starts within +-10 DOF of static_autofocus_regression_test, at most 12 frames and
// |error| <= DOF/4, the scan speed chosen from the sample (focus_probe.hpp). Each run's line and a summary
// line per texture and method are printed (docs/autofocus.md, "On the texture bank"). Met at 1000x on every
// texture but the large smooth regions; the misses (those, and the coarse textures at 5000x and 10000x) are
// the DISABLED_ tests, which print their figures when run.
#include "semvs/devices/sim/simulation.hpp"
#include "sim_fixture.hpp"
#include "static_methods.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

namespace semvs {
namespace {

const double kStarts[] = {-10.0, -7.3, -4.1, -1.7, -0.35, 0.0, 0.6, 2.3, 5.2, 8.1, 10.0};

struct BankSummary {
  int max_frames = 0;
  double max_abs_error_dof = 0;
  int failures = 0;  // runs with |error| > DOF/4
  int refused = 0;   // of those, runs that ended `no focus signal` (the start set back)
};

BankSummary runOnTexture(const std::string& texture, const char* name, const test::Method& method,
                         double magnification) {
  BankSummary sum;
  const test::BankTexture& t = test::bankTexture(texture);
  int k = 0;
  double microscope_time = 0;
  for (double d : kStarts) {
    Scene scene = test::withBankTexture(
        test::autofocusScene(magnification, {}, 11 + k++ + static_cast<uint64_t>(magnification)), texture);
    Simulation sim = makeSimulation(scene, loadRasterTexture(t.path, t.pixel_size));
    const double dof = sim.scene.sem.depthOfField();
    EXPECT_TRUE(sim.sem->setWorkingDistance(sim.sem->sampleFocusDistance(0) + d * dof));
    const double t0 = sim.clock->now();
    const AutofocusResult r = method(*sim.sem, dof);
    microscope_time += sim.clock->now() - t0;
    EXPECT_TRUE(r.status.isOk()) << r.summary();
    const double e = (sim.sem->workingDistance() - sim.sem->sampleFocusDistance(sim.clock->now())) / dof;
    sum.max_frames = std::max(sum.max_frames, r.frames_used);
    sum.max_abs_error_dof = std::max(sum.max_abs_error_dof, std::abs(e));
    if (std::abs(e) > 0.25) ++sum.failures, sum.refused += r.stop == AutofocusStop::kNoFocusSignal;
    std::printf("  %-14s %-5s %6.0fx start %+6.2f DOF: speed %d, %2d frames, error %+7.3f DOF  %s\n",
                texture.c_str(), name, magnification, d, r.scan_speed, r.frames_used, e, toString(r.stop));
  }
  std::printf(
      "| %-14s | %-5s | %6.0fx | %2d frames | max |e| %.3f DOF | %2d of 11 > DOF/4 (%d no focus signal) | "
      "%.0f s "
      "a run |\n",
      texture.c_str(), name, magnification, sum.max_frames, sum.max_abs_error_dof, sum.failures, sum.refused,
      microscope_time / 11);
  return sum;
}

bool available(const std::string& texture) {
  const test::BankTexture& t = test::bankTexture(texture);
  return !t.external || std::filesystem::exists(t.path);
}

void expectWithinTargets(const std::string& texture, double magnification) {
  if (!available(texture)) GTEST_SKIP() << texture << ": its file is missing (package visp-images-data)";
  for (const auto& [name, method] : {std::pair<const char*, test::Method>{"fit", test::fit},
                                     std::pair<const char*, test::Method>{"servo", test::servo}}) {
    const BankSummary s = runOnTexture(texture, name, method, magnification);
    EXPECT_LE(s.max_frames, 12) << texture << " " << name;
    EXPECT_EQ(s.failures, 0) << texture << " " << name << ": max |error| " << s.max_abs_error_dof << " DOF";
  }
}

class StaticBank : public ::testing::TestWithParam<std::string> {};

TEST_P(StaticBank, FitAndServoReachQuarterDofWithinTwelveFramesAt1000x) {
  expectWithinTargets(GetParam(), 1000);
}

INSTANTIATE_TEST_SUITE_P(Textures, StaticBank,
                         ::testing::Values("gold", "solvay", "klimt", "sparse", "low_contrast", "grating"),
                         [](const ::testing::TestParamInfo<std::string>& i) { return i.param; });

// Missed: the large smooth regions hold too little detail at the pixel scale for the normalized variance
// (3.1 DOF worst at 1000x).
TEST(StaticBankMissed, DISABLED_SmoothRegionsWithinQuarterDofAt1000x) {
  expectWithinTargets("smooth_regions", 1000);
}

// Missed: at 5000x and 10000x the photographs' and synthetic textures' texels are 2.5 to 36 pixels, and
// only gold (and low contrast, slowed, at 5000x) holds; docs/autofocus.md has the table.
TEST(StaticBankMissed, DISABLED_EveryTextureWithinQuarterDofAt5000x) {
  for (const test::BankTexture& t : test::textureBank()) {
    SCOPED_TRACE(t.name);
    expectWithinTargets(t.name, 5000);
  }
}

TEST(StaticBankMissed, DISABLED_EveryTextureWithinQuarterDofAt10000x) {
  for (const test::BankTexture& t : test::textureBank()) {
    SCOPED_TRACE(t.name);
    expectWithinTargets(t.name, 10000);
  }
}

}  // namespace
}  // namespace semvs
