// The servo on every texture of the bank (data/textures/README.md): 1000x, 1024x768, scan speed 2, the
// 5-deg tilted desired pose, 20 seeded starts in the servo's test box (+-30 um x, y; +-60 um z; +-10 deg
// rz; +-3 deg rx, ry). It prints per texture what the runs reached (converged; ended within the tolerances,
// converged or not; both; median iterations; limit violations) and asserts what must hold on any
// sample: no stage-limit violation and no false convergence (a run that says converged must be within 10x
// the tolerances). The target of 19 of 20 within the tolerances is one test per texture, DISABLED_ where it
// is not met (see there).
// SEMVS_BANK_TEXTURES=solvay,klimt runs only the textures named; SEMVS_BANK_STARTS=20 runs the 20 starts of
// the target (the suite runs the first 4 of the same seeded sequence: a start that does not converge costs
// the whole 300-iteration budget, ~14 s of CPU).
#include "servo_scenario.hpp"
#include "test_support.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

namespace semvs {
namespace {

// SEMVS_BANK_STARTS (2..200; default 4).
int bankStarts() {
  const char* e = std::getenv("SEMVS_BANK_STARTS");
  if (!e || !*e) return 4;
  const int n = std::atoi(e);
  if (n < 2 || n > 200) throw Error(std::string("SEMVS_BANK_STARTS: expected 2..200, got ") + e);
  return n;
}
const int kStarts = bankStarts();

bool withinTenTimesTheTolerances(const StagePose& e) {
  return std::abs(e.x) <= 200e-9 && std::abs(e.y) <= 200e-9 && std::abs(e.z) <= 10e-6 &&
         std::abs(e.rz_deg) <= 0.05 && std::abs(e.rx_deg) <= 1.0 && std::abs(e.ry_deg) <= 1.0;
}

struct BankFigures {
  int converged = 0, within = 0, converged_within = 0, false_convergence = 0, violations = 0;
  double median_iterations = 0;
  std::map<std::string, int> stops;
};

BankFigures runBankTexture(const test::BankTexture& t) {
  Scene scene = test::withBankTexture(loadScene(test::dataPath("scenes/default.yaml")), t.name);
  const auto texture = loadRasterTexture(t.path, t.pixel_size);  // once, not per run
  std::mt19937 gen(2024);
  BankFigures f;
  std::vector<int> iterations;
  // The desired view once per texture, as a lab would take it, for all the starts.
  const test::ScenarioDesiredView desired =
      test::acquireScenarioDesired(scene, HybridServoOptions(), texture);
  for (int k = 0; k < kStarts; ++k) {
    scene.stage.initial_pose = test::randomStart(scene.stage.desired_pose, gen);
    scene.sem.seed = 100 + k;
    const test::ScenarioResult r = test::runScenario(scene, HybridServoOptions(), desired, {}, texture);
    const StagePose& e = r.error;
    const bool within = test::withinIssueTolerances(e);  // where the run ended, converged or not
    f.converged += r.summary.converged;
    f.within += within;
    f.converged_within += r.summary.converged && within;
    f.false_convergence += r.summary.converged && !withinTenTimesTheTolerances(e);
    f.violations += r.summary.stage_limit_violations + r.stage_interventions;
    ++f.stops[toString(r.summary.stop_reason)];
    iterations.push_back(r.summary.iterations);
    std::printf(
        "%-14s start %2d %s %3d it  x %7.1f nm  y %7.1f nm  z %6.2f um  rx %7.3f  ry %7.3f  rz %7.4f deg  "
        "%s\n",
        t.name.c_str(), k, within ? "ok " : "BAD", r.summary.iterations, e.x * 1e9, e.y * 1e9, e.z * 1e6,
        e.rx_deg, e.ry_deg, e.rz_deg, r.summary.brief().c_str());
    std::fflush(stdout);
  }
  std::sort(iterations.begin(), iterations.end());
  f.median_iterations = 0.5 * (iterations[kStarts / 2 - 1] + iterations[kStarts / 2]);
  return f;
}

// SEMVS_BANK_TEXTURES=a,b runs only those bank textures (all if unset).
bool selected(const std::string& name) {
  const char* e = std::getenv("SEMVS_BANK_TEXTURES");
  if (!e || !*e) return true;
  return ("," + std::string(e) + ",").find("," + name + ",") != std::string::npos;
}

// A texture's figures, computed once for the tests of this file (per texture: each per-texture target
// runs as its own process and needs no other texture's runs). Null if not selected or its file is missing.
const BankFigures* figuresOf(const test::BankTexture& t) {
  static std::map<std::string, BankFigures> computed;
  const auto it = computed.find(t.name);
  if (it != computed.end()) return &it->second;
  if (!selected(t.name)) return nullptr;
  if (t.external && !std::filesystem::exists(t.path)) {
    std::printf("%s: %s missing (package visp-images-data), skipped\n", t.name.c_str(), t.path.c_str());
    return nullptr;
  }
  return &(computed[t.name] = runBankTexture(t));
}

// Every selected texture's figures, and their table.
std::map<std::string, BankFigures> bankFigures() {
  std::map<std::string, BankFigures> m;
  for (const test::BankTexture& t : test::textureBank())
    if (const BankFigures* f = figuresOf(t)) m[t.name] = *f;
  std::printf(
      "\ntexture          converged  within tolerances  both  median it  limit violations  false conv.  "
      "stops\n");
  for (const test::BankTexture& t : test::textureBank()) {
    const auto it = m.find(t.name);
    if (it == m.end()) continue;
    const BankFigures& f = it->second;
    std::string stops;
    for (const auto& [reason, n] : f.stops) stops += reason + " " + std::to_string(n) + "; ";
    std::printf("%-16s %5d/%d   %8d/%d      %4d   %7.1f   %10d   %12d      %s\n", t.name.c_str(), f.converged,
                kStarts, f.within, kStarts, f.converged_within, f.median_iterations, f.violations,
                f.false_convergence, stops.c_str());
  }
  std::fflush(stdout);
  return m;
}

TEST(TextureBankSlow, NoStageLimitViolationAndNoFalseConvergenceOnAnyTexture) {
  const auto figures = bankFigures();
  EXPECT_FALSE(figures.empty());
  for (const auto& [name, f] : figures) {
    EXPECT_EQ(f.violations, 0) << name;
    EXPECT_EQ(f.false_convergence, 0) << name;
  }
}

// The target: 19 of 20 starts converged within the tolerances on each texture of the bank that registers,
// one test per texture (a disabled one holds a target not met). Over the suite's default 4 starts no miss
// is allowed (one per 20 starts). Run with SEMVS_BANK_STARTS=20 (--gtest_also_run_disabled_tests).
// Measured with SEMVS_BANK_STARTS=20 (docs/servo.md, "The texture bank"): see each test.
void expectAllButOneInTwenty(const std::string& name) {
  const BankFigures* f = figuresOf(test::bankTexture(name));
  if (!f) GTEST_SKIP() << name << " not run (SEMVS_BANK_TEXTURES, or its file is missing)";
  std::printf("%s: %d of %d converged within the tolerances, median %.1f iterations\n", name.c_str(),
              f->converged_within, kStarts, f->median_iterations);
  EXPECT_GE(f->converged_within, kStarts - kStarts / 20) << name << " over " << kStarts << " starts";
}

// Figures of SEMVS_BANK_STARTS=20 with the scan speed chosen from the sample and the image drift followed
// (docs/servo.md, "A faint sample: a slower scan", "Image drift"); before, in brackets.
// 20/20, median 29.5 iterations, z within 0.25 um (20/20, median 32).
TEST(TextureBankSlow, NineteenOfTwentyWithinTheTolerancesOnGold) {
  expectAllButOneInTwenty("gold");
}
// 20/20 at scan speed 3, median 61.5, z within 0.79 um (20/20, median 62.5, at speed 2).
TEST(TextureBankSlow, NineteenOfTwentyWithinTheTolerancesOnSolvay) {
  expectAllButOneInTwenty("solvay");
}
// 20/20 at scan speed 3, median 60, z within 0.93 um (19/20, median 60.5: the miss 1.02 um off in z).
TEST(TextureBankSlow, NineteenOfTwentyWithinTheTolerancesOnKlimt) {
  expectAllButOneInTwenty("klimt");
}
// 20/20 at scan speed 8, median 62, z within 0.58 um (0/20 at speed 2: every run on the 300-iteration
// budget, no level's depth response measured above the frame noise).
TEST(TextureBankSlow, NineteenOfTwentyWithinTheTolerancesOnLowContrast) {
  expectAllButOneInTwenty("low_contrast");
}
// 20/20 at scan speed 6, median 60.5, z within 0.86 um (15/20 at speed 2, median 146.5: the misses converged
// 1.01 .. 1.62 um off in z).
TEST(TextureBankSlow, NineteenOfTwentyWithinTheTolerancesOnSparse) {
  expectAllButOneInTwenty("sparse");
}

}  // namespace
}  // namespace semvs
