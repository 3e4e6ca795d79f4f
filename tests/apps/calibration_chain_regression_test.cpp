// A lab's whole chain on the simulated SEM, the servo given none of the simulator's truth: 12 rendered views
// of the chessboard -> `semvs-calibrate --model auto` -> `semvs-calibrate-stage` -> `semvs-autofocus --method
// sweep --beam-output` -> `semvs-servo --camera --stage-calibration --beam` from seeded starts in the servo's
// test box (docs/servo.md), at 1000x and at another magnification, pixel scale and working distance. The
// truth is used only to judge: the final pose against the desired one (stage poses), the files against the
// scene. SEMVS_CHAIN_STARTS=N runs N starts per case (20 for the README's figure; the suite runs 4).
#include "cli_test_support.hpp"
#include "semvs/calibration/camera_file.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>

namespace semvs {
namespace {

struct ChainCase {
  const char* name;
  double magnification;
  double px_per_m_per_mag;
  double working_distance;  // metres
  double pattern_spacing;   // metres: a 9 x 7 chessboard that leaves room in the field to move
  // Metres per texture pixel; 0: the scene's (60 nm: the gold texture covers 123 um, less than the field
  // below about 900x, where the rest of the frame is flat grey).
  double texture_pixel_size = 0;
};

int startsPerCase() {
  const char* n = std::getenv("SEMVS_CHAIN_STARTS");
  return n ? std::max(1, std::atoi(n)) : 4;
}

// Runs a tool; its JSON output (if `json` is not empty) parsed. Fails the test on a non-zero exit.
test::CommandResult runTool(const std::string& command) {
  const test::CommandResult r = test::runCommand("timeout 900 " + command);
  EXPECT_EQ(r.exit_code, 0) << command << "\n" << r.err;
  return r;
}

class CalibrationChain : public ::testing::TestWithParam<ChainCase> {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory(std::string("CalibrationChain_") + GetParam().name);
    scene_ = loadScene(test::dataPath("scenes/default.yaml"));
    scene_.sem.magnification = GetParam().magnification;
    scene_.sem.px_per_m_per_mag = GetParam().px_per_m_per_mag;
    scene_.sem.working_distance = GetParam().working_distance;
    if (GetParam().texture_pixel_size > 0) scene_.sample.texture_pixel_size = GetParam().texture_pixel_size;
    // The stage at its home pose while the lab calibrates: the pattern in the middle of the field.
    scene_.stage.initial_pose = StagePose();
    home_ = dir_ + "/home.yaml";
    saveScene(scene_, home_);
  }

  // The calibration files from the rendered views, the stage's views and a focus sweep; each checked
  // against the truth it must reach.
  void calibrate() {
    const std::string pattern = dir_ + "/pattern.yaml";
    char spacing[32];
    std::snprintf(spacing, sizeof spacing, "%.9g", GetParam().pattern_spacing);
    test::writeFile(pattern, std::string("type: chessboard\ncols: 9\nrows: 7\nspacing: ") + spacing + "\n");
    runTool(test::app("semvs-simulate") + " --scene " + home_ + " --calibration-set 12 --pattern " + pattern +
            " --out " + dir_ + "/views");
    std::string images;
    for (int i = 0; i < 12; ++i)
      images += " " + dir_ + "/views/view_" + (i < 10 ? "0" : "") + std::to_string(i) + ".png";
    camera_ = dir_ + "/calib.yaml";
    runTool(test::app("semvs-calibrate") + " --pattern " + pattern + " --model auto --output " + camera_ +
            images);
    const CameraModel cam = loadCameraModel(camera_);
    EXPECT_EQ(cam.kind, CameraModelKind::kParallel) << "--model auto at " << GetParam().magnification << "x";
    EXPECT_NEAR(cam.px / scene_.sem.pxPerMetre(), 1.0, 5e-4);
    EXPECT_NEAR(cam.py / scene_.sem.pyPerMetre(), 1.0, 5e-4);

    stage_ = dir_ + "/stage.yaml";
    runTool(test::app("semvs-calibrate-stage") + " --scene " + home_ + " --camera " + camera_ +
            " --pattern " + pattern + " --output " + stage_);
    const StagePose cMf = loadStageCalibration(stage_).sem_from_stage_base;
    const vpHomogeneousMatrix error = semFromStageBase(scene_).inverse() * toHomogeneous(cMf);
    EXPECT_LE(vpMath::deg(error.getThetaUVector().getTheta()), 0.1);
    EXPECT_LE(std::hypot(error[0][3], error[1][3]), 1e-6);

    beam_ = dir_ + "/beam.yaml";
    runTool(test::app("semvs-autofocus") + " --scene " + home_ + " --method sweep --beam-output " + beam_);
  }

  std::string dir_, home_, camera_, stage_, beam_;
  Scene scene_;
};

TEST_P(CalibrationChain,
       ServoOnTheCalibratedFilesConvergesWithinTolerancesFrom19Of20StartsAndNeverLeavesLimits) {
  calibrate();
  if (HasFailure()) return;
  std::mt19937_64 rng(2025);
  std::uniform_real_distribution<double> u(-1, 1);
  const StagePose d = scene_.stage.desired_pose;
  // The box's x-y extent is the 1000x field's; at a higher magnification it shrinks with the field, so that
  // the desired view still overlaps the start's (beyond it the coarse registration refuses, unmoved).
  const double xy = 30e-6 * std::min(1.0, 1000 / GetParam().magnification);
  const int n = startsPerCase();
  int converged = 0;
  for (int i = 0; i < n; ++i) {
    Scene s = scene_;
    s.stage.initial_pose = {d.x + xy * u(rng),     d.y + xy * u(rng),     d.z + 60e-6 * u(rng),
                            d.rx_deg + 3 * u(rng), d.ry_deg + 3 * u(rng), d.rz_deg + 10 * u(rng)};
    const std::string scene_file = dir_ + "/start" + std::to_string(i) + ".yaml",
                      json = dir_ + "/run" + std::to_string(i) + ".json";
    saveScene(s, scene_file);
    const test::CommandResult r = test::runCommand(
        "timeout 900 " + test::app("semvs-servo") + " --scene " + scene_file + " --camera " + camera_ +
        " --stage-calibration " + stage_ + " --beam " + beam_ + " --max-iterations 600 --json " + json);
    const nlohmann::json j = nlohmann::json::parse(test::readFile(json), nullptr, false);
    ASSERT_TRUE(j.is_object()) << r.err;
    EXPECT_EQ(j["camera_source"], camera_);
    EXPECT_EQ(j["stage_calibration_source"], stage_);
    EXPECT_EQ(j["beam_source"], beam_);
    EXPECT_EQ(j["stage_limit_violations"].get<int>(), 0) << "start " << i;
    const nlohmann::json& e = j["final_pose_error"];
    const bool within =
        std::abs(e["x_m"].get<double>()) <= 20e-9 && std::abs(e["y_m"].get<double>()) <= 20e-9 &&
        std::abs(e["z_m"].get<double>()) <= 1e-6 && std::abs(e["rx_deg"].get<double>()) <= 0.1 &&
        std::abs(e["ry_deg"].get<double>()) <= 0.1 && std::abs(e["rz_deg"].get<double>()) <= 0.005;
    std::printf(
        "%s start %d %s: %s after %d iterations, error x %.1f nm y %.1f nm z %.3f um rx %.4f ry %.4f "
        "rz %.5f deg%s\n",
        GetParam().name, i, s.stage.initial_pose.toString().c_str(),
        j["stop_reason"].get<std::string>().c_str(), j["iterations"].get<int>(), e["x_m"].get<double>() * 1e9,
        e["y_m"].get<double>() * 1e9, e["z_m"].get<double>() * 1e6, e["rx_deg"].get<double>(),
        e["ry_deg"].get<double>(), e["rz_deg"].get<double>(), within ? "" : " (outside the tolerances)");
    converged += j["converged"].get<bool>() && within;
  }
  std::printf("%s: %d of %d starts converged within the tolerances\n", GetParam().name, converged, n);
  // 19 of 20: at most one start in twenty may miss.
  EXPECT_GE(converged, n - n / 20);
}

// 1000x as the default scene; 2000x with a chessboard of 2.5 um (the 5 um one nearly fills the 57 x 43 um
// field); and another pixel scale (6000 px/m per unit magnification) at 1500x and a 7 mm working distance.
INSTANTIATE_TEST_SUITE_P(Cases, CalibrationChain,
                         ::testing::Values(ChainCase{"m1000", 1000, 8970, 5e-3, 5e-6},
                                           ChainCase{"m2000", 2000, 8970, 5e-3, 2.5e-6},
                                           ChainCase{"m1500_px6000_wd7mm", 1500, 6000, 7e-3, 5e-6}),
                         [](const ::testing::TestParamInfo<ChainCase>& info) { return info.param.name; });

// 500x (DOF 67 um), with the gold texture at 120 nm per pixel so that the sample fills the 228 x 171 um
// field: 20 of 20 starts within the tolerances (max |z| 0.16 um). It was 14 of 20, the other 6 stopping as
// converged 1.3 to 3.7 um off in z (the far estimate's spikes at the goal, and the running mean holding the
// pairs of the approach: docs/servo.md). At the scene's 60 nm the 123 um sample lies in a flat grey frame.
INSTANTIATE_TEST_SUITE_P(LowMagnification, CalibrationChain,
                         ::testing::Values(ChainCase{"m500_texture120nm", 500, 8970, 5e-3, 5e-6, 120e-9}),
                         [](const ::testing::TestParamInfo<ChainCase>& info) { return info.param.name; });

}  // namespace
}  // namespace semvs
