// semvs-servo --stage-calibration FILE --beam FILE: the servo's cMf and beam from a lab's files. Files
// written from the simulator's truth give the run the simulator's truth gives; a bad file is one line naming
// it and the key, exit 1; a missing one exit 2.
#include "cli_test_support.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

namespace semvs {
namespace {

class ServoStageCalibrationCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory("ServoStageCalibrationCli");
    scene_ = loadScene(test::dataPath("scenes/default.yaml"));
  }
  test::CommandResult servo(const std::string& args) {
    return test::runCommand("timeout 300 " + test::app("semvs-servo") + " --scene " +
                            test::dataPath("scenes/default.yaml") + " " + args);
  }
  std::string truthStageFile() {
    return test::writeStageCalibration(dir_ + "/stage.yaml", toStagePose(semFromStageBase(scene_)), 1);
  }
  std::string truthBeamFile() {
    const BeamModel b = beamModelFromSettings(scene_.sem);
    BeamFile f;
    f.alpha_rad = b.alpha, f.probe_diameter_m = b.probe_size,
    f.working_distance_m = scene_.sem.working_distance;
    const std::string path = dir_ + "/beam.yaml";
    saveBeamModel(f, path);
    return path;
  }
  std::string dir_;
  Scene scene_;
};

// Five iterations of the deterministic simulation: every number of the summary and every printed iteration
// equal, only the sources differ.
TEST_F(ServoStageCalibrationCli, TruthFilesGiveTheSameRunAsTheSimulatorsTruth) {
  const std::string stage = truthStageFile(), beam = truthBeamFile();
  const std::string a = dir_ + "/sim.json", b = dir_ + "/files.json";
  const test::CommandResult ra = servo("--max-iterations 5 --json " + a);
  const test::CommandResult rb =
      servo("--max-iterations 5 --json " + b + " --stage-calibration " + stage + " --beam " + beam);
  EXPECT_EQ(ra.exit_code, rb.exit_code) << ra.err << rb.err;
  nlohmann::json ja = nlohmann::json::parse(test::readFile(a), nullptr, false);
  nlohmann::json jb = nlohmann::json::parse(test::readFile(b), nullptr, false);
  ASSERT_TRUE(ja.is_object() && jb.is_object()) << ra.err << rb.err;
  EXPECT_EQ(ja["stage_calibration_source"], "simulator");
  EXPECT_EQ(ja["beam_source"], "simulator");
  EXPECT_EQ(jb["stage_calibration_source"], stage);
  EXPECT_EQ(jb["beam_source"], beam);
  EXPECT_EQ(ja["iterations"].get<int>(), 5);
  test::expectSameSummaryBut(ja, jb, {"stage_calibration_source", "beam_source"});
  EXPECT_EQ(ra.out, rb.out);
}

// The file is what the servo uses: a beam half as wide gives another run.
TEST_F(ServoStageCalibrationCli, AnotherBeamGivesAnotherRun) {
  BeamFile f;
  const BeamModel b = beamModelFromSettings(scene_.sem);
  f.alpha_rad = 0.5 * b.alpha, f.probe_diameter_m = b.probe_size, f.working_distance_m = 5e-3;
  const std::string beam = dir_ + "/half.yaml";
  saveBeamModel(f, beam);
  const test::CommandResult ra = servo("--max-iterations 5");
  const test::CommandResult rb = servo("--max-iterations 5 --beam " + beam);
  EXPECT_NE(ra.out, rb.out);
}

TEST_F(ServoStageCalibrationCli, ABadStageFileIsOneLineNamingTheKeyExit1) {
  const std::string path = dir_ + "/bad.yaml";
  test::writeFile(
      path,
      "sem_from_stage_base: [0, 0, .nan, 180, 0, 0]\nsem_from_stage_base_std: [0, 0, 0, 0, 0, 0]\n"
      "views: 3\nrms_px: 0.1\n");
  test::expectOneLine(servo("--max-iterations 5 --stage-calibration " + path), 1,
                      path + ": key sem_from_stage_base[z] is not finite");
}

TEST_F(ServoStageCalibrationCli, AMissingBeamFileIsAUsageErrorExit2) {
  test::expectOneLine(servo("--max-iterations 5 --beam " + dir_ + "/none.yaml"), 2, "--beam");
}

}  // namespace
}  // namespace semvs
