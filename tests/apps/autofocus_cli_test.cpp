// semvs-autofocus's verdict and its scan speed: a search that does not converge exits 1 with one line and its
// outputs written; a faint sample is searched at a slower scan, which the JSON and one line on stderr say.
#include "cli_test_support.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>

namespace semvs {
namespace {

nlohmann::json readJson(const std::string& path) {
  return nlohmann::json::parse(test::readFile(path), nullptr, false);
}

TEST(AutofocusCli, AServoSearchOutOfFramesExitsOneSayingNotConvergedWithItsJsonWritten) {
  const std::string dir = test::scratchDirectory("AutofocusCliNotConverged");
  const std::string json = dir + "/af.json";
  const test::CommandResult r =
      test::runCommand(test::app("semvs-autofocus") + " --scene " + test::dataPath("scenes/default.yaml") +
                       " --method servo --frames 3 --initial-defocus 150e-6 --json " + json);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_EQ(test::lastLine(r.err).rfind("semvs-autofocus: not converged: frame budget exhausted", 0), 0u)
      << r.err;
  const nlohmann::json j = readJson(json);
  ASSERT_TRUE(j.is_object()) << test::readFile(json);
  EXPECT_FALSE(j["converged"].get<bool>());
  EXPECT_EQ(j["frames_used"].get<int>(), 3);
}

// The fit's `finished` (its refinements done, the last still moving the vertex) is an estimate: exit 0 with a
// line saying it is unconfirmed.
TEST(AutofocusCli, AFitEndingFinishedExitsZeroSayingUnconfirmedWithinDofOver4) {
  const std::string dir = test::scratchDirectory("AutofocusCliUnconfirmed");
  const std::string json = dir + "/af.json";
  const test::CommandResult r =
      test::runCommand(test::app("semvs-autofocus") + " --scene " + test::dataPath("scenes/default.yaml") +
                       " --method fit --initial-defocus 1.66667e-4 --json " + json);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(test::lastLine(r.err).rfind("semvs-autofocus: fit: unconfirmed", 0), 0u) << r.err;
  const nlohmann::json j = readJson(json);
  ASSERT_TRUE(j.is_object());
  EXPECT_EQ(j["stop_reason"].get<std::string>(), "finished");
  EXPECT_LE(std::abs(j["final_focus_error_m"].get<double>()), 0.25 * j["dof_m"].get<double>());
}

TEST(AutofocusCli, ADynamicRunOnALowContrastSampleIsRefusedWithExitOneAndTheWorkingDistanceBack) {
  const std::string dir = test::scratchDirectory("AutofocusCliRefused");
  const std::string json = dir + "/af.json";
  const test::CommandResult r = test::runCommand(
      test::app("semvs-autofocus") + " --scene " + test::dataPath("scenes/bank_low_contrast_1000x.yaml") +
      " --method dynamic --motion sine:axis=z,max_speed=10e-6,period=20 --frames 200 --json " + json);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  const nlohmann::json j = readJson(json);
  ASSERT_TRUE(j.is_object());
  EXPECT_EQ(j["stop_reason"].get<std::string>(), "no focus signal");
  EXPECT_TRUE(j["restored_last_good_wd"].get<bool>());
  EXPECT_EQ(j["frames"].get<int>(), 7);
}

TEST(AutofocusCli, AConvergedFitExitsZeroAtTheMicroscopesSpeedOnGold) {
  const std::string dir = test::scratchDirectory("AutofocusCliGold");
  const std::string json = dir + "/af.json";
  const test::CommandResult r =
      test::runCommand(test::app("semvs-autofocus") + " --scene " + test::dataPath("scenes/default.yaml") +
                       " --method fit --initial-defocus 0 --json " + json);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = readJson(json);
  ASSERT_TRUE(j.is_object());
  EXPECT_TRUE(j["converged"].get<bool>());
  EXPECT_EQ(j["scan_speed"].get<int>(), 2);
  EXPECT_EQ(r.err.find("searched at scan speed"), std::string::npos) << r.err;
}

TEST(AutofocusCli, ALowContrastSampleIsSearchedSlowerWithinDofOver4AndTheJsonSaysAtWhichSpeed) {
  const std::string dir = test::scratchDirectory("AutofocusCliLowContrast");
  const std::string json = dir + "/af.json";
  const test::CommandResult r = test::runCommand(test::app("semvs-autofocus") + " --scene " +
                                                 test::dataPath("scenes/bank_low_contrast_1000x.yaml") +
                                                 " --method fit --initial-defocus -120e-6 --json " + json);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("searched at scan speed"), std::string::npos) << r.err;
  const nlohmann::json j = readJson(json);
  ASSERT_TRUE(j.is_object());
  EXPECT_GE(j["scan_speed"].get<int>(), 7);
  EXPECT_EQ(j["initial_scan_speed"].get<int>(), 2);
  EXPECT_GT(j["noise_share"].get<double>(), 0.9);
  EXPECT_LE(std::abs(j["final_focus_error_m"].get<double>()), 0.25 * j["dof_m"].get<double>());
}

}  // namespace
}  // namespace semvs
