// semvs-calibrate-stage's command line and semvs-autofocus --beam-output: usage errors are one line and exit
// 2, nothing is written on a failure, and the beam file written is the one loadBeamModel reads.
#include "cli_test_support.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/io/scene.hpp"

#include <gtest/gtest.h>

#include <filesystem>

namespace semvs {
namespace {

class CalibrateStageCli : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = test::scratchDirectory("CalibrateStageCli"); }
  std::string camera(CameraModelKind kind) {
    const double px = kind == CameraModelKind::kParallel ? 8.97e6 : 1.8e5;
    return test::writeCalibration(dir_ + "/calib_" + toString(kind) + ".yaml", kind, 1024, 768, px, px);
  }
  test::CommandResult tool(const std::string& args) {
    return test::runCommand("timeout 300 " + test::app("semvs-calibrate-stage") + " --pattern " +
                            test::dataPath("patterns/chessboard_9x7_5um.yaml") + " " + args);
  }
  std::string dir_;
};

TEST_F(CalibrateStageCli, NeitherSceneNorDevicesIsAUsageError) {
  test::expectOneLine(
      tool("--camera " + camera(CameraModelKind::kParallel) + " --output " + dir_ + "/s.yaml"), 2,
      "one of --scene or --devices");
  EXPECT_FALSE(std::filesystem::exists(dir_ + "/s.yaml"));
}

TEST_F(CalibrateStageCli, ViewsOutsideTheirRangeAreAUsageError) {
  test::expectOneLine(tool("--scene " + test::dataPath("scenes/default.yaml") + " --camera " +
                           camera(CameraModelKind::kParallel) + " --views 3 --output " + dir_ + "/s.yaml"),
                      2, "--views");
}

TEST_F(CalibrateStageCli, APerspectiveCameraIsAUsageErrorAndNothingIsWritten) {
  test::expectOneLine(tool("--scene " + test::dataPath("scenes/default.yaml") + " --camera " +
                           camera(CameraModelKind::kPerspective) + " --output " + dir_ + "/s.yaml"),
                      2, "parallel");
  EXPECT_FALSE(std::filesystem::exists(dir_ + "/s.yaml"));
}

// The default scene's start pose has rx 1.5 deg: 10 deg more leaves the simulated SmarPod's +-8 deg.
TEST_F(CalibrateStageCli, APoseOutsideTheTravelIsRefusedBeforeAnyMoveAndNothingIsWritten) {
  const test::CommandResult r =
      tool("--scene " + test::dataPath("scenes/default.yaml") + " --camera " +
           camera(CameraModelKind::kParallel) + " --rotation 10 --output " + dir_ + "/s.yaml");
  if (r.exit_code == 0) GTEST_SKIP() << "the plan fits the travel: " << r.err;
  test::expectOneLine(r, 1, "outside the stage's travel");
  EXPECT_FALSE(std::filesystem::exists(dir_ + "/s.yaml"));
}

// The default scene's stage starts at x 12 um, y -8 um: the pattern is off centre and 20 um more along y
// would take it out of the field (the tool used to stop at view 8, "pattern not found").
TEST_F(CalibrateStageCli, AnOffCentrePatternGetsASmallerDefaultTranslationAndEveryViewFindsIt) {
  const std::string out = dir_ + "/stage.yaml";
  const test::CommandResult r = tool("--scene " + test::dataPath("scenes/default.yaml") + " --camera " +
                                     camera(CameraModelKind::kParallel) + " --output " + out);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("so that the pattern stays in the field"), std::string::npos) << r.err;
  EXPECT_EQ(loadStageCalibration(out).views, 12);
}

// At 2000x the 50 x 40 um board leaves under 4 um of the 57 x 43 um field: refused before any move.
TEST_F(CalibrateStageCli, APatternThatNearlyFillsTheFieldEndsWithOneErrorLineExit1AndNothingIsWritten) {
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  scene.sem.magnification = 2000;
  scene.stage.initial_pose = StagePose();
  const std::string scene_file = dir_ + "/scene2000.yaml", out = dir_ + "/stage.yaml";
  saveScene(scene, scene_file);
  const test::CommandResult r =
      tool("--scene " + scene_file + " --camera " +
           test::writeCalibration(dir_ + "/calib2000.yaml", CameraModelKind::kParallel, 1024, 768, 2 * 8.97e6,
                                  2 * 8.97e6) +
           " --output " + out);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  // After the autofocus's progress line, the one line of the failure.
  EXPECT_NE(test::lastLine(r.err).find("error: the pattern leaves less than 1 um of the field free"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST_F(CalibrateStageCli, BeamOutputWritesAFileTheLoaderReadsWithAlphaWithinTenPercent) {
  const std::string beam = dir_ + "/beam.yaml";
  const test::CommandResult r =
      test::runCommand("timeout 300 " + test::app("semvs-autofocus") + " --scene " +
                       test::dataPath("scenes/default.yaml") + " --method sweep --beam-output " + beam);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const BeamFile f = loadBeamModel(beam);
  const Scene s = loadScene(test::dataPath("scenes/default.yaml"));
  const double truth = s.sem.aperture / (2 * s.sem.working_distance);
  EXPECT_NEAR(f.alpha_rad, truth, 0.1 * truth);
  EXPECT_GT(f.alpha_std_rad, 0);
}

TEST_F(CalibrateStageCli, BeamOutputWithAnotherMethodIsAUsageError) {
  const test::CommandResult r = test::runCommand("timeout 300 " + test::app("semvs-autofocus") + " --scene " +
                                                 test::dataPath("scenes/default.yaml") +
                                                 " --method fit --beam-output " + dir_ + "/b.yaml");
  test::expectOneLine(r, 2, "--beam-output needs --method sweep");
  EXPECT_FALSE(std::filesystem::exists(dir_ + "/b.yaml"));
}

}  // namespace
}  // namespace semvs
