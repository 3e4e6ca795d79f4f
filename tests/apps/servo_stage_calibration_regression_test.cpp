// semvs-servo with a stage calibration that is off (cMf turned by 2 deg about each axis and moved by 20 um
// along each; rotated about the stage base's origin) and a camera whose px is 3 % off: the servo still
// converges, within the servo's tolerances of the true desired pose, from 5 seeded starts in its test box
// (docs/servo.md).
#include "cli_test_support.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

namespace semvs {
namespace {

TEST(ServoStageCalibrationRegression, ConvergesFromFiveStartsWithCmf2DegAnd20umOffAndPx3PercentOff) {
  const std::string dir = test::scratchDirectory("ServoStageCalibrationRegression");
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  // The stage base turned by 2 deg about each of its axes (about its origin, the sample point at pose zero)
  // and moved by 20 um along each SEM axis.
  vpHomogeneousMatrix off = semFromStageBase(scene) * toHomogeneous({0, 0, 0, 2.0, 2.0, 2.0});
  for (int i = 0; i < 3; ++i) off[i][3] += 20e-6;
  const StagePose cMf = toStagePose(off);
  const std::string stage = test::writeStageCalibration(dir + "/stage.yaml", cMf, 12);
  const std::string camera =
      test::writeCalibration(dir + "/calib.yaml", CameraModelKind::kParallel, scene.sem.width,
                             scene.sem.height, 1.03 * scene.sem.pxPerMetre(), scene.sem.pyPerMetre());

  // The servo's test box around the desired pose (docs/servo.md).
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> u(-1, 1);
  const StagePose d = scene.stage.desired_pose;
  int converged = 0;
  for (int i = 0; i < 5; ++i) {
    scene.stage.initial_pose = {d.x + 30e-6 * u(rng),  d.y + 30e-6 * u(rng),  d.z + 60e-6 * u(rng),
                                d.rx_deg + 3 * u(rng), d.ry_deg + 3 * u(rng), d.rz_deg + 10 * u(rng)};
    const std::string scene_file = dir + "/scene" + std::to_string(i) + ".yaml",
                      json = dir + "/run" + std::to_string(i) + ".json";
    saveScene(scene, scene_file);
    const test::CommandResult r = test::runCommand(
        "timeout 600 " + test::app("semvs-servo") + " --scene " + scene_file + " --stage-calibration " +
        stage + " --camera " + camera + " --max-iterations 600 --json " + json);
    const nlohmann::json j = nlohmann::json::parse(test::readFile(json), nullptr, false);
    ASSERT_TRUE(j.is_object()) << r.err;
    const nlohmann::json& e = j["final_pose_error"];
    std::printf(
        "start %d %s: %s after %d iterations, error x %.1f nm y %.1f nm z %.3f um rx %.4f ry %.4f "
        "rz %.5f deg\n",
        i, scene.stage.initial_pose.toString().c_str(), j["stop_reason"].get<std::string>().c_str(),
        j["iterations"].get<int>(), e["x_m"].get<double>() * 1e9, e["y_m"].get<double>() * 1e9,
        e["z_m"].get<double>() * 1e6, e["rx_deg"].get<double>(), e["ry_deg"].get<double>(),
        e["rz_deg"].get<double>());
    EXPECT_EQ(j["stage_calibration_source"], stage);
    EXPECT_TRUE(j["converged"].get<bool>()) << r.out;
    EXPECT_LE(std::abs(e["x_m"].get<double>()), 20e-9);
    EXPECT_LE(std::abs(e["y_m"].get<double>()), 20e-9);
    EXPECT_LE(std::abs(e["z_m"].get<double>()), 1e-6);
    EXPECT_LE(std::abs(e["rx_deg"].get<double>()), 0.1);
    EXPECT_LE(std::abs(e["ry_deg"].get<double>()), 0.1);
    EXPECT_LE(std::abs(e["rz_deg"].get<double>()), 0.005);
    EXPECT_EQ(j["stage_limit_violations"].get<int>(), 0);
    converged += j["converged"].get<bool>();
  }
  EXPECT_EQ(converged, 5);
}

}  // namespace
}  // namespace semvs
