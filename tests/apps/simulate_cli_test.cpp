// semvs-simulate as a user meets it: usage errors exit 2 with one line naming the argument; a bad scene
// names the file and the key; the three modes write what they promise.
#include "test_support.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace semvs {
namespace {

namespace fs = std::filesystem;

std::string defaultScene() {
  return test::dataPath("scenes/default.yaml");
}

// A complete scene (every required key) with `extra` lines appended to the sem section, replacing the keys
// they name.
std::string sceneText(const std::string& extra = "") {
  std::string sem =
      "  image_size: [1024, 768]\n  magnification: 1000\n  px_per_m_per_mag: 8970\n"
      "  working_distance: 5.0e-3\n  aperture: 30.0e-6\n  screen_pixel: 1.0e-4\n  scan_speed: 2\n"
      "  projection: parallel\n  seed: 1\n";
  std::string tail = extra;
  for (size_t at = 0; at < tail.size();) {
    const size_t end = tail.find('\n', at);
    const std::string line = tail.substr(at, end - at);
    const std::string key = line.substr(0, line.find(':') + 1);
    const size_t old = sem.find(key);
    if (old != std::string::npos) sem.erase(old, sem.find('\n', old) - old + 1);
    at = end == std::string::npos ? tail.size() : end + 1;
  }
  return "sem:\n" + sem + tail + "sample:\n  texture: " + test::dataPath("textures/gold.png") +
         "\n  texture_pixel_size: 60.0e-9\n";
}

TEST(SimulateCli, UsageErrorsExitTwoWithOneLineNamingTheArgument) {
  const std::string exe = test::app("semvs-simulate");
  struct Case {
    std::string args, must_contain;
  } cases[] = {
      {"", "--scene"},
      {"--scene " + defaultScene(), "one of --frame, --focus-sweep or --calibration-set"},
      {"--scene " + defaultScene() + " --frame /tmp/x.png --pose 1,2,3", "--pose"},
      {"--scene " + defaultScene() + " --focus-sweep 1:2 --out /tmp/x", "--focus-sweep"},
      {"--scene " + defaultScene() + " --focus-sweep 4.9e-3:5.1e-3:abc --out /tmp/x", "FROM:TO:STEP"},
      {"--scene " + defaultScene() + " --calibration-set 3 --out /tmp/x", "--pattern"},
      {"--scene " + defaultScene() + " --bogus", "--bogus"},
  };
  for (const Case& c : cases) {
    const test::CommandResult r = test::runCommand(exe + " " + c.args);
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.err;
    EXPECT_EQ(test::lineCount(r.err), 1) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.must_contain), std::string::npos) << c.args << "\n" << r.err;
  }
}

TEST(SimulateCli, BadSceneNamesTheFileAndTheKey) {
  const std::string dir = test::scratchDirectory("SimulateCliBadScene");
  std::ofstream(dir + "/bad.yaml") << sceneText("  magnification: -5\n");
  const test::CommandResult r = test::runCommand(test::app("semvs-simulate") + " --scene " + dir +
                                                 "/bad.yaml --frame " + dir + "/f.png");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_EQ(test::lineCount(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("bad.yaml: key 'sem.magnification': expected a number in [10, 500000], got '-5'"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(dir + "/f.png"));
}

TEST(SimulateCli, RendersOneFrameOfTheSceneSize) {
  const std::string dir = test::scratchDirectory("SimulateCliFrame");
  const test::CommandResult r = test::runCommand(test::app("semvs-simulate") + " --scene " + defaultScene() +
                                                 " --frame " + dir + "/f.png --pose 1e-6,0,0,0,0,2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const cv::Mat img = cv::imread(dir + "/f.png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 1024);
  EXPECT_EQ(img.rows, 768);
  EXPECT_EQ(img.type(), CV_8UC1);
}

TEST(SimulateCli, FocusSweepWritesFramesCsvAndPlot) {
  const std::string dir = test::scratchDirectory("SimulateCliSweep");
  const test::CommandResult r = test::runCommand(test::app("semvs-simulate") + " --scene " + defaultScene() +
                                                 " --focus-sweep 4.90e-3:5.06e-3:20e-6 --out " + dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream csv(dir + "/sweep.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header, "working_distance_m,focus_error_m,normalized_variance,gradient_energy");
  int rows = 0;
  std::string line;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 9);
  EXPECT_TRUE(fs::exists(dir + "/sweep.png"));
  EXPECT_TRUE(fs::exists(dir + "/frame_0008.png"));
}

TEST(SimulateCli, CalibrationSetWritesViewsAndGroundTruth) {
  const std::string dir = test::scratchDirectory("SimulateCliCalib");
  const test::CommandResult r = test::runCommand(
      test::app("semvs-simulate") + " --scene " + defaultScene() + " --calibration-set 4 --pattern " +
      test::dataPath("patterns/chessboard_9x7_5um.yaml") + " --out " + dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(dir + "/ground_truth.json");
  const nlohmann::json gt = nlohmann::json::parse(in);
  EXPECT_DOUBLE_EQ(gt.at("px").get<double>(), 8970.0 * 1000);
  EXPECT_DOUBLE_EQ(gt.at("py").get<double>(), 8970.0 * 1000);
  ASSERT_EQ(gt.at("views").size(), 4u);
  for (const auto& v : gt.at("views")) {
    EXPECT_TRUE(fs::exists(dir + "/" + v.at("image").get<std::string>()));
    EXPECT_EQ(v.at("points_px").size(), 63u);
    EXPECT_EQ(v.at("cMo").at("xyz_rxyz_deg").size(), 6u);
  }
  // Rotations about z spread from 0 to 40 deg (the stage's rz, seen in the SEM frame as -rz: y_c = -y_F).
  EXPECT_NEAR(gt["views"][3]["stage_pose"][5].get<double>(), 40.0, 1e-9);
}

// Detected chessboard corners against the ground truth's points_px: no systematic offset (the drift and the
// centre of projection are in the ground truth), and a spread at the level of the image noise.
void expectGroundTruthMatchesDetections(const std::string& dir) {
  std::ifstream in(dir + "/ground_truth.json");
  const nlohmann::json gt = nlohmann::json::parse(in);
  const int cols = gt["pattern"]["cols"], rows = gt["pattern"]["rows"];
  for (const auto& v : gt["views"]) {
    const cv::Mat img = cv::imread(dir + "/" + v["image"].get<std::string>(), cv::IMREAD_GRAYSCALE);
    std::vector<cv::Point2f> corners;
    ASSERT_TRUE(cv::findChessboardCornersSB(img, {cols, rows}, corners)) << v["image"];
    cv::cornerSubPix(img, corners, {5, 5}, {-1, -1},
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
    cv::Point2d mean(0, 0);
    double sq = 0;
    for (const auto& p : v["points_px"]) {
      const cv::Point2d q(p[0].get<double>(), p[1].get<double>());
      double best = 1e9;
      cv::Point2d best_d;
      for (const auto& c : corners) {
        const cv::Point2d d = cv::Point2d(c) - q;
        if (d.dot(d) < best) best = d.dot(d), best_d = d;
      }
      mean += best_d;
      sq += best;
    }
    const double n = static_cast<double>(v["points_px"].size());
    mean /= n;
    EXPECT_LT(std::hypot(mean.x, mean.y), 0.05) << v["image"] << " offset " << mean;
    EXPECT_LT(std::sqrt(sq / n), 0.35) << v["image"];
  }
}

TEST(SimulateCli, CalibrationGroundTruthMatchesTheRenderedCornersParallel) {
  const std::string dir = test::scratchDirectory("SimulateCliCalibTruthParallel");
  const test::CommandResult r = test::runCommand(
      test::app("semvs-simulate") + " --scene " + defaultScene() + " --calibration-set 4 --pattern " +
      test::dataPath("patterns/chessboard_9x7_5um.yaml") + " --out " + dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expectGroundTruthMatchesDetections(dir);
}

TEST(SimulateCli, CalibrationGroundTruthMatchesTheRenderedCornersPerspective) {
  const std::string dir = test::scratchDirectory("SimulateCliCalibTruthPerspective");
  std::ofstream(dir + "/scene.yaml") << sceneText(
      "  magnification: 100\n  projection: perspective\n  perspective_distance: 0.01\n  scan_speed: 5\n");
  std::ofstream(dir + "/pattern.yaml") << "type: chessboard\ncols: 9\nrows: 7\nspacing: 60.0e-6\n";
  const test::CommandResult r = test::runCommand(test::app("semvs-simulate") + " --scene " + dir +
                                                 "/scene.yaml --calibration-set 3 --pattern " + dir +
                                                 "/pattern.yaml --out " + dir + "/set");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expectGroundTruthMatchesDetections(dir + "/set");
}

}  // namespace
}  // namespace semvs
