#include "semvs/devices/sim/sample_texture.hpp"

#include "semvs/core/status.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <fstream>

namespace semvs {
namespace {

TEST(RasterTexture, TexelCentresFollowFramesMd) {
  cv::Mat img = cv::Mat::zeros(10, 16, CV_8U);
  img.at<uchar>(3, 5) = 255;  // row 3, column 5
  const double p = 20e-9;
  auto tex = makeRasterTexture(img, p);
  EXPECT_DOUBLE_EQ(tex->width(), 16 * p);
  EXPECT_DOUBLE_EQ(tex->height(), 10 * p);
  const double sx = (5 + 0.5 - 8) * p, sy = -(3 + 0.5 - 5) * p;
  EXPECT_NEAR(tex->sample(sx, sy, 0), 1.0, 1e-6);
  EXPECT_NEAR(tex->sample(sx + p, sy, 0), 0.0, 1e-6);
  EXPECT_NEAR(tex->sample(sx, sy + p / 2, 0), 0.5, 1e-6);  // bilinear: +sY is up, towards row 2
  // A footprint of 2 x 2 texels centred on the bright texel covers its bilinear tent (integral p^2).
  EXPECT_NEAR(tex->sample(sx, sy, 2 * p), 0.25, 1e-6);
  // Outside: the background, the image's mean.
  EXPECT_NEAR(tex->sample(1.0, 1.0, 0), 1.0 / 160.0, 1e-6);
  EXPECT_NEAR(tex->background(), 1.0 / 160.0, 1e-6);
}

TEST(TexturePyramid, LevelsShareTheTexelOriginAndTheirBlurIsKnown) {
  // A linear ramp survives pyrDown exactly (symmetric kernel) away from the edges: sampling level k
  // at the texel positions the pyramid claims must give the ramp's value there.
  const int n = 512;
  cv::Mat ramp(n, n, CV_32F);
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c)
      ramp.at<float>(r, c) = static_cast<float>(0.2 + 0.6 * (0.7 * c + 0.3 * r) / n);
  const double p = 10e-9;
  const TexturePyramid pyr = TexturePyramid::build(ramp, p, 0.5);
  ASSERT_GE(pyr.numLevels(), 5);
  for (int k = 1; k < 5; ++k) {
    const cv::Mat& L = pyr.levels[k];
    for (int y = L.rows / 2 - 3; y < L.rows / 2 + 3; ++y)
      for (int x = L.cols / 2 - 3; x < L.cols / 2 + 3; ++x) {
        const double sx = pyr.x0 + x * pyr.texel(k), sy = pyr.y0 - y * pyr.texel(k);
        // texel (c, r) of the ramp is at sX = (c + 0.5 - n/2) p, sY = -(r + 0.5 - n/2) p
        const double c = sx / p - 0.5 + n / 2.0, r = -sy / p - 0.5 + n / 2.0;
        EXPECT_NEAR(L.at<float>(y, x), 0.2 + 0.6 * (0.7 * c + 0.3 * r) / n, 2e-5) << "level " << k;
      }
  }
  // An impulse spreads to the variance the renderer subtracts: t0^2 (4^k - 1) / 3 from the kernels.
  cv::Mat impulse = cv::Mat::zeros(n, n, CV_32F);
  impulse.at<float>(n / 2, n / 2) = 1.0f;
  const TexturePyramid ip = TexturePyramid::build(impulse, p, 0.0);
  const double ix = (n / 2 + 0.5 - n / 2.0) * p;
  for (int k = 1; k < 5; ++k) {
    const cv::Mat& L = ip.levels[k];
    double sum = 0, m2 = 0;
    for (int y = 0; y < L.rows; ++y)
      for (int x = 0; x < L.cols; ++x) {
        const double w = L.at<float>(y, x), dx = ip.x0 + x * ip.texel(k) - ix;
        sum += w;
        m2 += w * dx * dx;
      }
    const double kernels = p * p * (std::pow(4.0, k) - 1) / 3;
    EXPECT_NEAR(m2 / sum, kernels, 1e-3 * kernels) << "level " << k;
    const double tk = ip.texel(k);
    EXPECT_NEAR(ip.variance(k), kernels + (tk * tk - p * p) / 6, 1e-30);
  }
}

TEST(RasterTexture, LoadErrorsNameTheFile) {
  const std::string dir = test::scratchDirectory("raster_texture_errors");
  const std::string missing = dir + "/missing.png";
  std::string e = test::errorOf([&] { loadRasterTexture(missing, 20e-9); });
  EXPECT_NE(e.find(missing), std::string::npos) << e;
  EXPECT_NE(e.find("texture file not found"), std::string::npos) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos);
  const std::string not_image = dir + "/text.png";
  test::writeFile(not_image, "this is not a PNG\n");
  e = test::errorOf([&] { loadRasterTexture(not_image, 20e-9); });
  EXPECT_NE(e.find(not_image), std::string::npos) << e;
  EXPECT_NE(e.find("not an image"), std::string::npos) << e;
  const std::string good = dir + "/good.png";
  ASSERT_TRUE(cv::imwrite(good, cv::Mat(8, 8, CV_8U, cv::Scalar(100))));
  e = test::errorOf([&] { loadRasterTexture(good, -1.0); });
  EXPECT_NE(e.find("pixel_size"), std::string::npos) << e;
  EXPECT_NE(e.find(good), std::string::npos) << e;
  auto tex = loadRasterTexture(good, 50e-9);
  EXPECT_NEAR(tex->sample(0, 0, 0), 100 / 255.0, 1e-6);
  // 16-bit images are scaled to [0, 1].
  const std::string wide = dir + "/wide.png";
  ASSERT_TRUE(cv::imwrite(wide, cv::Mat(8, 8, CV_16U, cv::Scalar(65535 / 4))));
  EXPECT_NEAR(loadRasterTexture(wide, 50e-9)->sample(0, 0, 0), 0.25, 1e-4);
}

TEST(PatternSpec, LoadsAndRefusesBadFilesWithOneLine) {
  const std::string dir = test::scratchDirectory("pattern_spec");
  const std::string good = dir + "/good.yaml";
  test::writeFile(good, "type: circles\ncols: 5\nrows: 4\nspacing: 2.5e-6\n");
  const PatternSpec spec = loadPatternSpec(good);
  EXPECT_EQ(spec.type, PatternSpec::Type::kCircles);
  EXPECT_EQ(spec.cols, 5);
  EXPECT_EQ(spec.rows, 4);
  EXPECT_DOUBLE_EQ(spec.spacing, 2.5e-6);

  struct Case {
    std::string text, key, expect;
  };
  const std::vector<Case> cases = {
      {"cols: 9\nrows: 7\nspacing: 5e-6\n", "type", "missing key"},
      {"type: chessboard\nrows: 7\nspacing: 5e-6\n", "cols", "missing key"},
      {"type: chessboard\ncols: 9\nrows: 7\n", "spacing", "missing key"},
      {"type: squares\ncols: 9\nrows: 7\nspacing: 5e-6\n", "type", "chessboard or circles"},
      {"type: chessboard\ncols: nine\nrows: 7\nspacing: 5e-6\n", "cols", "integer"},
      {"type: chessboard\ncols: 9.5\nrows: 7\nspacing: 5e-6\n", "cols", "integer"},
      {"type: chessboard\ncols: 9\nrows: [7]\nspacing: 5e-6\n", "rows", "scalar"},
      {"type: chessboard\ncols: 9\nrows: 0\nspacing: 5e-6\n", "rows", "[3, 200]"},
      {"type: circles\ncols: 9\nrows: 1\nspacing: 5e-6\n", "rows", "[2, 200] (circle centres)"},
      {"type: chessboard\ncols: 9\nrows: 7\nspacing: .nan\n", "spacing", "finite"},
      {"type: chessboard\ncols: 9\nrows: 7\nspacing: -5e-6\n", "spacing", "positive"},
      {"type: chessboard\ncols: 9\nrows: 7\nspacing: 0\n", "spacing", "positive"},
      {"type: chessboard\ncols: 9\nrows: 7\nspacing: five\n", "spacing", "number"},
      {"type: chessboard\ncols: 9\nrows: 7\nspacing: 5e-6\nspcing: 1\n", "spcing", "unknown key"},
      {"type: [chessboard\n", "", "not valid YAML"},
      {"- 1\n- 2\n", "", "expected a map"},
  };
  int i = 0;
  for (const Case& c : cases) {
    const std::string path = dir + "/bad" + std::to_string(i++) + ".yaml";
    test::writeFile(path, c.text);
    const std::string e = test::errorOf([&] { loadPatternSpec(path); });
    EXPECT_NE(e.find(path), std::string::npos) << e;
    EXPECT_NE(e.find(c.key), std::string::npos) << e;
    EXPECT_NE(e.find(c.expect), std::string::npos) << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
  const std::string e = test::errorOf([&] { loadPatternSpec(dir + "/none.yaml"); });
  EXPECT_NE(e.find("none.yaml: pattern file not found"), std::string::npos) << e;
}

TEST(PatternTexture, PointsAndSquaresAreWhereTheSpecSays) {
  PatternSpec spec;
  spec.cols = 4;
  spec.rows = 3;
  spec.spacing = 1e-6;
  const auto pts = patternPoints(spec);
  ASSERT_EQ(pts.size(), 12u);
  EXPECT_DOUBLE_EQ(pts[0].x, -1.5e-6);
  EXPECT_DOUBLE_EQ(pts[0].y, 1e-6);
  EXPECT_DOUBLE_EQ(pts[1].x, -0.5e-6);
  EXPECT_DOUBLE_EQ(pts[4].y, 0.0);
  EXPECT_DOUBLE_EQ(pts[11].x, 1.5e-6);
  EXPECT_DOUBLE_EQ(pts[11].y, -1e-6);

  auto tex = makePatternTexture(spec);
  EXPECT_DOUBLE_EQ(tex->width(), 7e-6);
  EXPECT_DOUBLE_EQ(tex->height(), 6e-6);
  const double s = spec.spacing, h = s / 2;
  // The square up-left of the first inner corner is black, its right and lower neighbours white.
  EXPECT_EQ(tex->sample(pts[0].x - h, pts[0].y + h, 0), 0.0);
  EXPECT_EQ(tex->sample(pts[0].x + h, pts[0].y + h, 0), 1.0);
  EXPECT_EQ(tex->sample(pts[0].x - h, pts[0].y - h, 0), 1.0);
  EXPECT_EQ(tex->sample(pts[0].x + h, pts[0].y - h, 0), 0.0);
  // The margin (one square) and the background are white.
  EXPECT_EQ(tex->sample(pts[0].x - s - h, pts[0].y + h, 0), 1.0);
  EXPECT_EQ(tex->sample(10e-6, 0, 0), 1.0);
  // A footprint centred on a corner sees half black.
  EXPECT_NEAR(tex->sample(pts[5].x, pts[5].y, 0.5 * s), 0.5, 1e-9);
  // The raster the renderer uses agrees with the analytic pattern (bilinear between exact texels).
  const TexturePyramid* pyr = tex->pyramid();
  ASSERT_NE(pyr, nullptr);
  const cv::Mat& L = pyr->levels[0];
  int checked = 0;
  for (int y = 0; y < L.rows; y += 7)
    for (int x = 0; x < L.cols; x += 5) {
      const double sx = pyr->x0 + x * pyr->pixel_size, sy = pyr->y0 - y * pyr->pixel_size;
      EXPECT_EQ(L.at<float>(y, x), static_cast<float>(tex->sample(sx, sy, 0))) << x << "," << y;
      ++checked;
    }
  EXPECT_GT(checked, 1000);

  PatternSpec circles = spec;
  circles.type = PatternSpec::Type::kCircles;
  auto ct = makePatternTexture(circles);
  EXPECT_DOUBLE_EQ(ct->width(), 5e-6);
  EXPECT_EQ(ct->sample(pts[0].x, pts[0].y, 0), 0.0);
  EXPECT_EQ(ct->sample(pts[0].x + 0.26 * s, pts[0].y, 0), 1.0);
  EXPECT_EQ(ct->sample(pts[0].x + 0.24 * s, pts[0].y, 0), 0.0);
  // Disc area: a footprint of one spacing around a centre is pi / 16 black.
  EXPECT_NEAR(ct->sample(pts[6].x, pts[6].y, s), 1 - 3.14159265358979 / 16, 0.01);
  PatternSpec bad = spec;
  bad.spacing = -1;
  EXPECT_THROW(makePatternTexture(bad), Error);
}

// A key that is a list gave yaml-cpp's conversion error (no file named, exit 1 in the tools), not one line.
TEST(PatternSpec, AKeyThatIsAListIsRefusedNamingTheFile) {
  const std::string path = test::scratchDirectory("pattern_spec_list_key") + "/pattern.yaml";
  test::writeFile(path, "type: chessboard\n[cols]: 9\nrows: 7\nspacing: 5e-6\n");
  const std::string e = test::errorOf([&] { loadPatternSpec(path); });
  EXPECT_NE(e.find(path), std::string::npos) << e;
  EXPECT_NE(e.find("got a list"), std::string::npos) << e;
}

// yaml-cpp keeps a repeated key and a lookup takes the first: a second "cols" would be ignored without a
// word.
TEST(PatternSpec, AKeyGivenTwiceIsRefusedNamingTheFileAndTheKey) {
  const std::string path = test::scratchDirectory("pattern_spec_twice") + "/pattern.yaml";
  test::writeFile(path, "type: chessboard\ncols: 9\nrows: 7\nspacing: 5e-6\ncols: 7\n");
  const std::string e = test::errorOf([&] { loadPatternSpec(path); });
  EXPECT_NE(e.find(path), std::string::npos) << e;
  EXPECT_NE(e.find("key 'cols' is given twice"), std::string::npos) << e;
}

// OpenCV's chessboard detectors throw (a multi-line text) for fewer than 3 inner corners either way: the
// file is refused when it is loaded. A circle grid of 2 is what findCirclesGrid can find.
TEST(PatternSpec, ChessboardOfTwoInnerCornersIsRefusedAndCirclesOfTwoLoad) {
  const std::string dir = test::scratchDirectory("pattern_spec_two");
  test::writeFile(dir + "/board.yaml", "type: chessboard\ncols: 2\nrows: 7\nspacing: 5e-6\n");
  const std::string e = test::errorOf([&] { loadPatternSpec(dir + "/board.yaml"); });
  EXPECT_NE(
      e.find("board.yaml': key 'cols': expected an integer in [3, 200] (inner corners of a chessboard), "
             "got 2"),
      std::string::npos)
      << e;
  PatternSpec spec;
  spec.cols = 2;
  EXPECT_THROW(spec.validate(), Error);
  test::writeFile(dir + "/circles.yaml", "type: circles\ncols: 2\nrows: 2\nspacing: 5e-6\n");
  EXPECT_EQ(loadPatternSpec(dir + "/circles.yaml").cols, 2);
}

// A 1 MB value with a newline in it is echoed cut and on one line.
TEST(PatternSpec, LongValueIsEchoedCutOnOneLine) {
  const std::string path = test::scratchDirectory("pattern_spec_long") + "/pattern.yaml";
  test::writeFile(
      path, "type: \"chess\\nboard" + std::string(1 << 20, 'x') + "\"\ncols: 9\nrows: 7\nspacing: 5e-6\n");
  const std::string e = test::errorOf([&] { loadPatternSpec(path); });
  EXPECT_NE(
      e.find("key 'type': expected chessboard or circles, got 'chess board" + std::string(49, 'x') + "...'"),
      std::string::npos)
      << e;
  EXPECT_LT(e.size(), path.size() + 200) << e.size();
  EXPECT_EQ(e.find('\n'), std::string::npos);
}

}  // namespace
}  // namespace semvs
