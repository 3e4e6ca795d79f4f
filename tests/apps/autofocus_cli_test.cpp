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
