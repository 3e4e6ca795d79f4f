// examples/lab_servo, built out of tree against the installed package, run on the test plugin (the simulated
// pair in a shared library) with the files the calibration tools write: semvs-calibrate's calib.yaml from
// rendered views, semvs-calibrate-stage's stage.yaml, semvs-autofocus's beam.yaml. It converges within the
// servo's tolerances from the default scene's start; bad arguments and files are one line, exit 2 or 1.
#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <regex>
#include <sstream>

namespace semvs {
namespace {

// The default scene's start, relative to its desired pose [0, 0, 0, 5, 0, 0].
const char* kStart = "12e-6,-8e-6,30e-6,1.5,-1,4";

class LabServoRegression : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const test::CommandResult b = test::runCommand(SEMVS_LAB_SERVO_BUILD);
    built_ = b.exit_code == 0;
    if (!built_) build_log_ = b.out + b.err;
  }
  void SetUp() override {
    ASSERT_TRUE(built_) << build_log_;
    dir_ = test::scratchDirectory("LabServoRegression");
    // The plugin's scene: the default one with the stage at the goal, which is where the example takes the
    // desired view (the stage's pose when it starts).
    Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
    scene.stage.initial_pose = scene.stage.desired_pose;
    saveScene(scene, dir_ + "/goal.yaml");
    // The calibration tools' scene: the stage at zero, where the stage calibration's views keep the pattern
    // in the field (as tests/calibration/stage_calibration_regression_test.cpp runs it).
    scene.stage.initial_pose = StagePose();
    saveScene(scene, dir_ + "/calibration.yaml");
    test::writeFile(dir_ + "/devices.yaml", "scene: goal.yaml\n");
  }
  // Runs a tool; asserts it succeeded.
  void tool(const std::string& name, const std::string& args) {
    const test::CommandResult r = test::runCommand("timeout 300 " + test::app(name) + " " + args);
    ASSERT_EQ(r.exit_code, 0) << name << " " << args << "\n" << r.err;
  }
  // calib.yaml, stage.yaml and beam.yaml as a lab makes them, on the default scene's simulated devices.
  void calibrate() {
    const std::string scene = dir_ + "/calibration.yaml";
    const std::string pattern = test::dataPath("patterns/chessboard_9x7_5um.yaml");
    ASSERT_NO_FATAL_FAILURE(tool("semvs-simulate", "--scene " + scene + " --calibration-set 12 --pattern " +
                                                       pattern + " --out " + dir_ + "/views"));
    const nlohmann::json gt = nlohmann::json::parse(test::readFile(dir_ + "/views/ground_truth.json"));
    std::string images;
    for (const auto& v : gt["views"]) images += " " + dir_ + "/views/" + v["image"].get<std::string>();
    ASSERT_NO_FATAL_FAILURE(tool("semvs-calibrate", "--pattern " + pattern + " --model parallel --output " +
                                                        dir_ + "/calib.yaml" + images));
    ASSERT_NO_FATAL_FAILURE(tool("semvs-calibrate-stage", "--scene " + scene + " --camera " + dir_ +
                                                              "/calib.yaml --pattern " + pattern +
                                                              " --output " + dir_ + "/stage.yaml"));
    ASSERT_NO_FATAL_FAILURE(
        tool("semvs-autofocus", "--scene " + scene + " --method sweep --beam-output " + dir_ + "/beam.yaml"));
  }
  std::string files() const {
    return " --devices " + std::string(SEMVS_TEST_PLUGIN) + " --device-config " + dir_ +
           "/devices.yaml --camera " + dir_ + "/calib.yaml --stage-calibration " + dir_ +
           "/stage.yaml --beam " + dir_ + "/beam.yaml";
  }
  test::CommandResult labServo(const std::string& args) {
    return test::runCommand("timeout 300 " + std::string(SEMVS_LAB_SERVO) + " " + args + " </dev/null");
  }
  void expectOneLine(const test::CommandResult& r, int code, const std::string& must_contain) {
    EXPECT_EQ(r.exit_code, code) << r.err;
    EXPECT_EQ(test::lineCount(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(must_contain), std::string::npos) << "expected: " << must_contain << "\n" << r.err;
  }
  static bool built_;
  static std::string build_log_;
  std::string dir_;
};
bool LabServoRegression::built_ = false;
std::string LabServoRegression::build_log_;

TEST_F(LabServoRegression, ConvergesWithinTheServoTolerancesOnTheToolsFiles) {
  ASSERT_NO_FATAL_FAILURE(calibrate());
  const test::CommandResult r = labServo(files() + " --start " + kStart);
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  // One progress line per servo record: a registration record covers its two frames (W + wobble and W -
  // wobble), every other one frame; the last is the iteration count of the summary's brief report.
  std::smatch m;
  ASSERT_TRUE(std::regex_search(r.out, m, std::regex("converged after ([0-9]+) iterations"))) << r.out;
  const int iterations = std::stoi(m[1]);
  int last = 0;
  std::istringstream lines(r.out);
  const std::regex progress("iter +([0-9]+) (\\S+) +photometric_rms .*");
  for (std::string line; std::getline(lines, line);) {
    if (!std::regex_match(line, m, progress)) continue;
    EXPECT_EQ(std::stoi(m[1]), last + (m[2] == "register" ? 2 : 1)) << line;
    last = std::stoi(m[1]);
  }
  EXPECT_EQ(last, iterations) << r.out;
  // The error the stage reports (the simulated SmarPod's: its true pose, quantised), as the devices CLI
  // test reads it; the servo's acceptance tolerances (tests/control/servo_scenario.hpp).
  const std::regex error_line(
      "final pose error \\(stage's pose - desired\\): x=(\\S+) m y=(\\S+) m z=(\\S+) m rx=(\\S+) deg "
      "ry=(\\S+) deg rz=(\\S+) deg");
  ASSERT_TRUE(std::regex_search(r.out, m, error_line)) << r.out;
  double e[6];
  for (int i = 0; i < 6; ++i) e[i] = std::stod(m[i + 1]);
  std::printf(
      "lab_servo: converged in %d iterations, error x %.2g m y %.2g m z %.2g m rx %.3g ry %.3g rz %.3g deg\n",
      iterations, e[0], e[1], e[2], e[3], e[4], e[5]);
  EXPECT_LE(std::abs(e[0]), 20e-9);
  EXPECT_LE(std::abs(e[1]), 20e-9);
  EXPECT_LE(std::abs(e[2]), 1e-6);
  EXPECT_LE(std::abs(e[3]), 0.1);
  EXPECT_LE(std::abs(e[4]), 0.1);
  EXPECT_LE(std::abs(e[5]), 0.005);
}

// Without --start the operator moves the stage and presses Enter: here it is left at the goal, and the model
// files are the simulator's truth (the servo then converges where it starts).
TEST_F(LabServoRegression, WithoutAStartItWaitsForEnterAndServosFromWhereTheStageIs) {
  const Scene scene = loadScene(dir_ + "/goal.yaml");
  CalibrationFile camera;
  camera.model = CameraModelKind::kParallel;
  camera.width = scene.sem.width, camera.height = scene.sem.height;
  camera.px = scene.sem.pxPerMetre(), camera.py = scene.sem.pyPerMetre();
  camera.u0 = (camera.width - 1) / 2.0, camera.v0 = (camera.height - 1) / 2.0;
  saveCalibrationYaml(camera, dir_ + "/calib.yaml");
  StageCalibrationFile stage;
  stage.sem_from_stage_base = toStagePose(semFromStageBase(scene));
  stage.views = 1;
  saveStageCalibration(stage, dir_ + "/stage.yaml");
  const BeamModel b = beamModelFromSettings(scene.sem);
  BeamFile beam;
  beam.alpha_rad = b.alpha, beam.probe_diameter_m = b.probe_size;
  beam.working_distance_m = scene.sem.working_distance;
  saveBeamModel(beam, dir_ + "/beam.yaml");
  const test::CommandResult r =
      test::runCommand("echo | timeout 300 " + std::string(SEMVS_LAB_SERVO) + files());
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const std::size_t prompt = r.out.find("move the stage to the start pose, then press Enter\n");
  ASSERT_NE(prompt, std::string::npos) << r.out;
  EXPECT_LT(prompt, r.out.find("\niter ")) << r.out;
  EXPECT_NE(r.out.find("\nconverged after "), std::string::npos) << r.out;
}

// Usage errors are found before any device is opened: the calibration files need not exist yet.
TEST_F(LabServoRegression, AMissingFileIsOneLineNamingItExit2) {
  expectOneLine(labServo(files()), 2, "--camera: " + dir_ + "/calib.yaml: camera file not found");
}

TEST_F(LabServoRegression, AMalformedStartIsOneLineNamingItExit2) {
  for (const char* f : {"calib.yaml", "stage.yaml", "beam.yaml"}) test::writeFile(dir_ + "/" + f, "x: 1\n");
  expectOneLine(labServo(files() + " --start 1,2,3"), 2, "--start: expected x,y,z,rx,ry,rz");
  expectOneLine(labServo(files() + " --start 1,2,3,4,5,6,7"), 2, "--start: expected six values");
  expectOneLine(labServo(files() + " --speed 3"), 2, "--speed: unknown option");
  expectOneLine(labServo(" --camera " + dir_ + "/calib.yaml"), 2, "--devices: required");
}

TEST_F(LabServoRegression, ABadStageFileIsOneLineNamingTheKeyExit1) {
  test::writeFile(dir_ + "/calib.yaml", "x: 1\n");
  test::writeFile(dir_ + "/beam.yaml", "x: 1\n");
  test::writeFile(
      dir_ + "/stage.yaml",
      "sem_from_stage_base: [0, 0, .nan, 180, 0, 0]\nsem_from_stage_base_std: [0, 0, 0, 0, 0, 0]\n"
      "views: 3\nrms_px: 0.1\n");
  expectOneLine(labServo(files() + " --start " + kStart), 1,
                dir_ + "/stage.yaml: key sem_from_stage_base[z] is not finite");
}

}  // namespace
}  // namespace semvs
