// semvs-calibrate refuses what does not fit, on views rendered by `semvs-simulate --calibration-set`:
//   - a pattern file that does not describe the board in the images (7x5 or 9x7 asked, a 9x6 board shown):
//     every grid the detector assembles is rejected by the grid sanity checks, and the run fails with one
//     line saying so (the right 9x6 file on the same images calibrates);
//   - a solution whose rms is above --max-rms is not written (exit 1, the line names the rms and the model);
//   - one view from another camera (10 % more magnification) among twelve is flagged an outlier in
//     report.json, and --reject-outliers drops it and recovers px, py within 0.05 %.
#include "test_support.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <sys/wait.h>
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

namespace semvs {
namespace {

namespace fs = std::filesystem;

const std::string kBin = std::string(SEMVS_BINARY_DIR) + "/apps/";

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

struct ToolRun {
  int code = -1;
  std::string err;
};

ToolRun run(const std::string& cmd, const std::string& log) {
  const int status = std::system((cmd + " > " + log + ".out 2> " + log + ".err").c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(log + ".err")};
}

std::string lastLine(std::string t) {
  while (!t.empty() && t.back() == '\n') t.pop_back();
  const size_t p = t.rfind('\n');
  return p == std::string::npos ? t : t.substr(p + 1);
}

void writePattern(const std::string& path, int cols, int rows, double spacing) {
  std::ofstream p(path);
  p.precision(17);
  p << "type: chessboard\ncols: " << cols << "\nrows: " << rows << "\nspacing: " << spacing << "\n";
}

void writeScene(const std::string& path, double magnification) {
  std::ofstream s(path);
  s << "sem:\n  image_size: [1024, 768]\n  magnification: " << magnification
    << "\n  px_per_m_per_mag: 8970\n  working_distance: 5.0e-3\n  aperture: 30.0e-6\n  screen_pixel: "
       "1.0e-4\n  scan_speed: 2\n  projection: parallel\n  seed: 1\n"
    << "sample:\n  texture: " << test::dataPath("textures/gold.png") << "\n  texture_pixel_size: 50.0e-9\n"
    << "stage:\n  initial_pose: [0, 0, 0, 0, 0, 0]\n  desired_pose: [0, 0, 0, 0, 0, 0]\n";
}

// Renders n views of `pattern` at `magnification` into dir/name; returns the paths of the views `pick`
// (all when empty).
std::string renderSet(const std::string& dir, const std::string& name, double magnification, int n,
                      const std::string& pattern, const std::vector<int>& pick = {}) {
  writeScene(dir + "/" + name + ".yaml", magnification);
  const ToolRun r = run(kBin + "semvs-simulate --scene " + dir + "/" + name + ".yaml --calibration-set " +
                            std::to_string(n) + " --pattern " + pattern + " --out " + dir + "/" + name,
                        dir + "/" + name + "_simulate");
  EXPECT_EQ(r.code, 0) << r.err;
  const nlohmann::json gt = nlohmann::json::parse(slurp(dir + "/" + name + "/ground_truth.json"));
  std::string images;
  for (size_t i = 0; i < gt["views"].size(); ++i)
    if (pick.empty() || std::find(pick.begin(), pick.end(), static_cast<int>(i)) != pick.end())
      images += " " + dir + "/" + name + "/" + gt["views"][i]["image"].get<std::string>();
  return images;
}

// A 9x6 board of 5 um squares fills most of the frame at 1200x and 1500x and is cut by its edges in the
// views rotated most: there OpenCV's detector assembles 9x7 grids (the board's edge taken as a row) and 7x5
// grids (part of the board) in a few views: those views are given (the others, where nothing is found, only
// cost the detector's exhaustive search). Without the sanity checks both calibrate and exit 0.
struct WrongCase {
  int cols, rows;
  double magnification;
  std::vector<int> views;
};

class WrongPatternFile : public ::testing::TestWithParam<WrongCase> {};

TEST_P(WrongPatternFile, EveryGridIsRejectedAndTheRunFailsWithOneLine) {
  const WrongCase c = GetParam();
  const int cols = c.cols, rows = c.rows;
  const std::string dir =
      test::scratchDirectory("calibrate_sanity_" + std::to_string(cols) + "x" + std::to_string(rows));
  writePattern(dir + "/board.yaml", 9, 6, 5e-6);
  writePattern(dir + "/wrong.yaml", cols, rows, 5e-6);
  const std::string images = renderSet(dir, "set", c.magnification, 20, dir + "/board.yaml", c.views);

  const ToolRun wrong = run(kBin + "semvs-calibrate --pattern " + dir + "/wrong.yaml --model auto --output " +
                                dir + "/wrong_calib.yaml" + images,
                            dir + "/wrong");
  EXPECT_EQ(wrong.code, 1) << wrong.err;
  const std::string line = lastLine(wrong.err);
  EXPECT_EQ(line.rfind("semvs-calibrate: error: pattern not found in any", 0), 0u) << line;
  EXPECT_NE(line.find("grid rejected"), std::string::npos) << line;
  EXPECT_NE(line.find("check cols and rows"), std::string::npos) << line;
  EXPECT_FALSE(fs::exists(dir + "/wrong_calib.yaml"));
  // The progress lines give each refused grid its reason.
  EXPECT_NE(wrong.err.find("): grid rejected: "), std::string::npos) << wrong.err;

  const ToolRun right = run(kBin + "semvs-calibrate --pattern " + dir + "/board.yaml --model auto --output " +
                                dir + "/calib.yaml --report " + dir + "/report.json" + images,
                            dir + "/right");
  ASSERT_EQ(right.code, 0) << right.err;
  const nlohmann::json j = nlohmann::json::parse(slurp(dir + "/report.json"));
  for (const auto& v : j["views"]) EXPECT_TRUE(v["used"].get<bool>()) << v.dump().substr(0, 300);
}

INSTANTIATE_TEST_SUITE_P(NineBySixBoard, WrongPatternFile,
                         ::testing::Values(WrongCase{9, 7, 1200, {4, 17, 18, 19}},
                                           WrongCase{7, 5, 1500, {1, 3, 5}}),
                         [](const ::testing::TestParamInfo<WrongCase>& info) {
                           return "Asked" + std::to_string(info.param.cols) + "x" +
                                  std::to_string(info.param.rows);
                         });

class MixedSet : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory("calibrate_mixed");
    const double M = 2000, spacing = 0.6 * 1024 / 8 / (8970.0 * M);
    writePattern(dir_ + "/board.yaml", 9, 6, spacing);
    images_ = renderSet(dir_, "main", M, 12, dir_ + "/board.yaml");
    odd_ = dir_ + "/odd/view_00.png";
    renderSet(dir_, "odd", 1.1 * M, 1, dir_ + "/board.yaml");
    gt_ = nlohmann::json::parse(slurp(dir_ + "/main/ground_truth.json"));
  }
  ToolRun calibrate(const std::string& extra, const std::string& name) {
    return run(kBin + "semvs-calibrate --pattern " + dir_ + "/board.yaml --model auto --output " + dir_ +
                   "/" + name + ".yaml --report " + dir_ + "/" + name + ".json " + extra + images_ + " " +
                   odd_,
               dir_ + "/" + name);
  }
  nlohmann::json report(const std::string& name) {
    return nlohmann::json::parse(slurp(dir_ + "/" + name + ".json"));
  }
  std::string dir_, images_, odd_;
  nlohmann::json gt_;
};

TEST_F(MixedSet, TheOtherCamerasViewIsTheOnlyOutlier) {
  const ToolRun r = calibrate("--max-rms 1000", "flagged");
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = report("flagged");
  ASSERT_EQ(j["views"].size(), 13u);
  for (size_t i = 0; i < 13; ++i) {
    EXPECT_TRUE(j["views"][i]["used"].get<bool>());
    EXPECT_EQ(j["views"][i]["outlier"].get<bool>(), i == 12) << i << ": " << j["views"][i]["rms_px"];
  }
  EXPECT_TRUE(j["outlier_rejection"]["dropped"].empty());
}

TEST_F(MixedSet, ASolutionAboveMaxRmsIsNotWritten) {
  const ToolRun r = calibrate("", "default");
  EXPECT_EQ(r.code, 1) << r.err;
  const std::string line = lastLine(r.err);
  EXPECT_EQ(line.rfind("semvs-calibrate: error: rms ", 0), 0u) << line;
  EXPECT_NE(line.find("px of the parallel solution is above --max-rms 1 px"), std::string::npos) << line;
  EXPECT_NE(line.find("--model auto"), std::string::npos) << line;
  EXPECT_NE(line.find(odd_), std::string::npos) << line;
  EXPECT_FALSE(fs::exists(dir_ + "/default.yaml"));
  EXPECT_FALSE(fs::exists(dir_ + "/default.json"));
}

TEST_F(MixedSet, RejectOutliersDropsTheOtherCameraAndRecoversTheIntrinsics) {
  const ToolRun r = calibrate("--reject-outliers --magnification 2000", "rejected");
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = report("rejected");
  ASSERT_EQ(j["outlier_rejection"]["dropped"].size(), 1u);
  EXPECT_EQ(j["outlier_rejection"]["dropped"][0], odd_);
  EXPECT_FALSE(j["views"][12]["used"].get<bool>());
  EXPECT_TRUE(j["views"][12]["outlier"].get<bool>());
  EXPECT_NE(j["views"][12]["reason"].get<std::string>().find("outlier"), std::string::npos);
  EXPECT_EQ(j["model"], "parallel");
  EXPECT_NEAR(j["px"].get<double>() / gt_["px"].get<double>(), 1.0, 5e-4);
  EXPECT_NEAR(j["py"].get<double>() / gt_["py"].get<double>(), 1.0, 5e-4);
  EXPECT_LT(j["rms_px"].get<double>(), 0.3);
}

}  // namespace
}  // namespace semvs
