// semvs-calibrate end to end: outputs on real images, error paths with one-line messages and exit codes, and
// atomic outputs (a failed run leaves the previous files untouched).
#include "semvs/calibration/calibration_io.hpp"
#include "test_support.hpp"

#include <visp3/core/vpXmlParserCamera.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <sys/wait.h>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace semvs {
namespace {

namespace fs = std::filesystem;

const std::string kTool = std::string(SEMVS_BINARY_DIR) + "/apps/semvs-calibrate";
const std::string kGrid = "/usr/share/visp-images-data/ViSP-images/calibration/grid36-0";

struct ToolRun {
  int code = -1;
  std::string out, err;
};

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

ToolRun runTool(const std::string& dir, const std::string& args) {
  const std::string out = dir + "/stdout.txt", err = dir + "/stderr.txt";
  const int status = std::system((kTool + " " + args + " > " + out + " 2> " + err).c_str());
  ToolRun r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

std::string lastLine(const std::string& text) {
  std::string t = text;
  while (!t.empty() && t.back() == '\n') t.pop_back();
  const size_t p = t.rfind('\n');
  return p == std::string::npos ? t : t.substr(p + 1);
}

void writeText(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
}

std::string gridImages() {
  std::string s;
  for (int i = 1; i <= 4; ++i) s += " " + kGrid + std::to_string(i) + ".pgm";
  return s;
}

class CalibrateCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kGrid + "1.pgm")) GTEST_SKIP() << "visp-images-data is not installed";
    dir_ = test::scratchDirectory("calibrate_cli");
    writeText(dir_ + "/grid.yaml", "type: circles\ncols: 6\nrows: 6\nspacing: 0.03\n");
  }
  // Expects failure with exit 1, one line on stderr's last line containing `what`, and calib.yaml untouched.
  void expectFailure(const std::string& args, const std::string& what) {
    writeText(dir_ + "/calib.yaml", "previous\n");
    const ToolRun r = runTool(dir_, args + " --output " + dir_ + "/calib.yaml");
    EXPECT_EQ(r.code, 1) << r.err;
    const std::string line = lastLine(r.err);
    EXPECT_EQ(line.rfind("semvs-calibrate: error: ", 0), 0u) << r.err;
    EXPECT_NE(line.find(what), std::string::npos) << "expected '" << what << "' in: " << line;
    EXPECT_EQ(slurp(dir_ + "/calib.yaml"), "previous\n");
    for (const auto& e : fs::directory_iterator(dir_))
      EXPECT_EQ(e.path().filename().string().find(".calib.yaml.tmp"), std::string::npos) << e.path();
  }
  std::string dir_;
};

TEST_F(CalibrateCli, PerspectiveOnGrid36WritesLoadableFiles) {
  const ToolRun r = runTool(dir_, "--pattern " + dir_ + "/grid.yaml --model perspective --output " + dir_ +
                                      "/calib.yaml --report " + dir_ + "/report.json --plots " + dir_ +
                                      "/plots" + gridImages());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("model: perspective"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("image 4 of 4"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("iteration"), std::string::npos) << r.err;

  const CalibrationFile f = loadCalibrationYaml(dir_ + "/calib.yaml");
  EXPECT_EQ(f.model, CameraModelKind::kPerspective);
  EXPECT_EQ(f.width, 640u);
  EXPECT_EQ(f.height, 480u);
  EXPECT_EQ(f.visp_xml, "calib.xml");

  vpXmlParserCamera parser;
  vpCameraParameters cam;
  ASSERT_EQ(parser.parse(cam, dir_ + "/calib.xml", "semvs",
                         vpCameraParameters::perspectiveProjWithoutDistortion, 640, 480),
            vpXmlParserCamera::SEQUENCE_OK);
  EXPECT_NEAR(cam.get_px(), f.px, 1e-9 * f.px);
  EXPECT_NEAR(cam.get_py(), f.py, 1e-9 * f.py);
  EXPECT_NEAR(cam.get_u0(), f.u0, 1e-9);
  EXPECT_NEAR(cam.get_v0(), f.v0, 1e-9);

  const nlohmann::json j = nlohmann::json::parse(slurp(dir_ + "/report.json"));
  for (const char* key : {"model", "px", "py", "u0", "v0", "distortion", "rms_px", "views", "std"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["model"], "perspective");
  EXPECT_NEAR(j["px"].get<double>(), f.px, 1e-9 * f.px);
  ASSERT_EQ(j["views"].size(), 4u);
  for (const auto& v : j["views"]) {
    EXPECT_TRUE(v["used"].get<bool>());
    EXPECT_EQ(v["pose"].size(), 6u);
    EXPECT_LT(v["rms_px"].get<double>(), 1.0);
  }
  for (const char* k : {"k", "skew", "s1", "s2"}) EXPECT_TRUE(j["distortion"].contains(k)) << k;
  for (int i = 0; i < 4; ++i)
    EXPECT_TRUE(fs::exists(dir_ + "/plots/view_0" + std::to_string(i) + "_residuals.png"));
  EXPECT_TRUE(fs::exists(dir_ + "/plots/residuals_per_view.png"));
}

TEST_F(CalibrateCli, AutoReportsTheComparison) {
  const ToolRun r =
      runTool(dir_, "--pattern " + dir_ + "/grid.yaml --model auto --magnification 1 --output " + dir_ +
                        "/calib.yaml --report " + dir_ + "/report.json" + gridImages());
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(slurp(dir_ + "/report.json"));
  ASSERT_TRUE(j.contains("model_comparison"));
  EXPECT_TRUE(j["model_comparison"].contains("reason"));
  EXPECT_TRUE(j.contains("px_over_M"));
  // A real 640x480 camera 0.25 m from a 0.15 m target is far from orthographic.
  EXPECT_EQ(j["model"], "perspective") << j["model_comparison"]["reason"];
}

TEST_F(CalibrateCli, UnreadableImage) {
  writeText(dir_ + "/broken.png", "not an image");
  expectFailure(
      "--pattern " + dir_ + "/grid.yaml --model perspective" + gridImages() + " " + dir_ + "/broken.png",
      "broken.png: not an image OpenCV can decode");
}

TEST_F(CalibrateCli, PatternNotFoundAnywhere) {
  writeText(dir_ + "/chess.yaml", "type: chessboard\ncols: 9\nrows: 7\nspacing: 0.03\n");
  expectFailure("--pattern " + dir_ + "/chess.yaml --model perspective" + gridImages(),
                "pattern not found in any");
}

TEST_F(CalibrateCli, WrongPatternSize) {
  writeText(dir_ + "/wrong.yaml", "type: circles\ncols: 7\nrows: 6\nspacing: 0.03\n");
  expectFailure("--pattern " + dir_ + "/wrong.yaml --model perspective" + gridImages(),
                "check cols and rows");
}

TEST_F(CalibrateCli, NanOrMissingKeyInPatternFile) {
  writeText(dir_ + "/nan.yaml", "type: circles\ncols: 6\nrows: 6\nspacing: .nan\n");
  expectFailure("--pattern " + dir_ + "/nan.yaml --model perspective" + gridImages(), "spacing");
  writeText(dir_ + "/missing.yaml", "type: circles\ncols: 6\nspacing: 0.03\n");
  expectFailure("--pattern " + dir_ + "/missing.yaml --model perspective" + gridImages(), "rows");
}

TEST_F(CalibrateCli, TooFewUsableViews) {
  expectFailure("--pattern " + dir_ + "/grid.yaml --model perspective " + kGrid + "1.pgm " + kGrid + "2.pgm",
                "at least 3 usable views");
}

// Frontal views (in-plane rotations and shifts only) of a circle grid: an affine image of the plane, from
// which no focal length follows.
TEST_F(CalibrateCli, AllFrontalViewsAreDegenerateForPerspective) {
  std::string images;
  for (int v = 0; v < 4; ++v) {
    cv::Mat img(480, 640, CV_8UC1, cv::Scalar(235));
    const double a = 0.15 * v, s = 55.0, c = std::cos(a), sn = std::sin(a);
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 6; ++i) {
        const double x = (i - 2.5) * s, y = (j - 2.5) * s;
        const cv::Point2d p(320 + 7 * v + c * x - sn * y, 240 - 5 * v + sn * x + c * y);
        cv::circle(img, cv::Point(cvRound(p.x * 16), cvRound(p.y * 16)), 14 * 16, cv::Scalar(30), cv::FILLED,
                   cv::LINE_AA, 4);
      }
    const std::string path = dir_ + "/frontal" + std::to_string(v) + ".png";
    cv::imwrite(path, img);
    images += " " + path;
  }
  expectFailure("--pattern " + dir_ + "/grid.yaml --model perspective" + images, "degenerate views");
}

TEST_F(CalibrateCli, UsageErrorsExitTwo) {
  const ToolRun r = runTool(dir_, "--pattern " + dir_ + "/grid.yaml --model orthographic --output " + dir_ +
                                      "/c.yaml" + gridImages());
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(lastLine(r.err).rfind("semvs-calibrate: error: ", 0), 0u) << r.err;
  const ToolRun m = runTool(dir_, "--pattern " + dir_ + "/grid.yaml --model parallel" + gridImages());
  EXPECT_EQ(m.code, 2) << m.err;
}

}  // namespace
}  // namespace semvs
