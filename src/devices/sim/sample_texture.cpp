#include "semvs/devices/sim/sample_texture.hpp"
#include "semvs/io/yaml_document.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"

#include <yaml-cpp/yaml.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

namespace semvs {
namespace {

void checkPixelSize(double pixel_size, const std::string& who) {
  if (!(pixel_size > 0) || !std::isfinite(pixel_size)) {
    std::ostringstream s;
    s << who << ": pixel_size must be a positive number of metres, got " << pixel_size;
    throw Error(s.str());
  }
}

// Bilinear value of level 0 of a pyramid, background outside.
double bilinear(const TexturePyramid& p, double sx, double sy) {
  const cv::Mat& L = p.levels[0];
  const double x = (sx - p.x0) / p.pixel_size, y = (p.y0 - sy) / p.pixel_size;
  const double fx = std::floor(x), fy = std::floor(y);
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  const double ax = x - fx, ay = y - fy;
  auto at = [&](int c, int r) -> double {
    if (c < 0 || r < 0 || c >= L.cols || r >= L.rows) return p.background;
    return L.at<float>(r, c);
  };
  return (1 - ay) * ((1 - ax) * at(ix, iy) + ax * at(ix + 1, iy)) +
         ay * ((1 - ax) * at(ix, iy + 1) + ax * at(ix + 1, iy + 1));
}

// Mean of f over an n x n grid of points covering a square footprint centred at (sx, sy).
template <class F>
double boxAverage(F&& f, double sx, double sy, double footprint, int n) {
  if (footprint <= 0 || n <= 1) return f(sx, sy);
  double acc = 0;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i)
      acc += f(sx + ((i + 0.5) / n - 0.5) * footprint, sy + ((j + 0.5) / n - 0.5) * footprint);
  return acc / (n * n);
}

class RasterTexture : public SampleTexture {
 public:
  RasterTexture(const cv::Mat& grey, double pixel_size) {
    checkPixelSize(pixel_size, "makeRasterTexture");
    if (grey.empty() || grey.channels() != 1 || (grey.depth() != CV_8U && grey.depth() != CV_32F))
      throw Error("makeRasterTexture: expected a non-empty single-channel 8-bit or float image");
    width_ = grey.cols * pixel_size;
    height_ = grey.rows * pixel_size;
    const double mean = cv::mean(grey)[0] / (grey.depth() == CV_8U ? 255.0 : 1.0);
    pyramid_ = TexturePyramid::build(grey, pixel_size, mean);
  }
  double sample(double sx, double sy, double footprint) const override {
    const int n = std::clamp(static_cast<int>(std::ceil(2 * footprint / pyramid_.pixel_size)), 1, 16);
    return boxAverage([this](double x, double y) { return bilinear(pyramid_, x, y); }, sx, sy, footprint, n);
  }
  double width() const override { return width_; }
  double height() const override { return height_; }
  double background() const override { return pyramid_.background; }
  const TexturePyramid* pyramid() const override { return &pyramid_; }

 private:
  double width_, height_;
  TexturePyramid pyramid_;
};

class PatternTexture : public SampleTexture {
 public:
  explicit PatternTexture(const PatternSpec& spec) : spec_(spec) {
    spec.validate();
    const bool chess = spec.type == PatternSpec::Type::kChessboard;
    // Squares (or spacings) across the extent, margins included.
    const int nx = chess ? spec.cols + 3 : spec.cols + 1;
    const int ny = chess ? spec.rows + 3 : spec.rows + 1;
    width_ = nx * spec.spacing;
    height_ = ny * spec.spacing;
    // Texels per spacing: fine enough for ~5000x with a 5 um pattern, at most 4096 texels a side.
    const int n = std::clamp(4096 / std::max(nx, ny), 8, 128);
    const double t = spec.spacing / n;
    cv::Mat raster(ny * n, nx * n, CV_32F);
    for (int r = 0; r < raster.rows; ++r) {
      float* row = raster.ptr<float>(r);
      const double sy = -(r + 0.5 - raster.rows / 2.0) * t;
      for (int c = 0; c < raster.cols; ++c) {
        const double sx = (c + 0.5 - raster.cols / 2.0) * t;
        if (chess) {
          // Square edges fall on texel edges, so the value at the centre is the texel's exact coverage.
          row[c] = static_cast<float>(value(sx, sy));
        } else {
          row[c] = static_cast<float>(circleCoverage(sx, sy, t));
        }
      }
    }
    pyramid_ = TexturePyramid::build(raster, t, 1.0);
  }

  double sample(double sx, double sy, double footprint) const override {
    return boxAverage([this](double x, double y) { return value(x, y); }, sx, sy, footprint, 16);
  }
  double width() const override { return width_; }
  double height() const override { return height_; }
  double background() const override { return 1.0; }
  const TexturePyramid* pyramid() const override { return &pyramid_; }

 private:
  // The analytic pattern at a point: 0 black, 1 white.
  double value(double sx, double sy) const {
    const double s = spec_.spacing;
    if (spec_.type == PatternSpec::Type::kChessboard) {
      const double qx = std::floor(sx / s + (spec_.cols + 1) / 2.0);
      const double qy = std::floor(-sy / s + (spec_.rows + 1) / 2.0);
      if (qx < 0 || qy < 0 || qx > spec_.cols || qy > spec_.rows) return 1.0;
      return (static_cast<long>(qx + qy) % 2 == 0) ? 0.0 : 1.0;
    }
    return distanceToNearestCentre(sx, sy) < s / 4 ? 0.0 : 1.0;
  }
  double distanceToNearestCentre(double sx, double sy) const {
    const double s = spec_.spacing;
    const double i = std::clamp(std::round(sx / s + (spec_.cols - 1) / 2.0), 0.0, spec_.cols - 1.0);
    const double j = std::clamp(std::round(-sy / s + (spec_.rows - 1) / 2.0), 0.0, spec_.rows - 1.0);
    return std::hypot(sx - (i - (spec_.cols - 1) / 2.0) * s, sy + (j - (spec_.rows - 1) / 2.0) * s);
  }
  // Area coverage of a texel of side t centred at (sx, sy): exact away from a disc edge, 16 x 16
  // supersampled across it.
  double circleCoverage(double sx, double sy, double t) const {
    const double d = distanceToNearestCentre(sx, sy) - spec_.spacing / 4;
    if (std::abs(d) > 0.75 * t) return d < 0 ? 0.0 : 1.0;
    return boxAverage([this](double x, double y) { return value(x, y); }, sx, sy, t, 16);
  }

  PatternSpec spec_;
  double width_, height_;
  TexturePyramid pyramid_;
};

std::string nodeText(const YAML::Node& n) {
  if (n.IsScalar()) return "'" + echoed(n.Scalar()) + "'";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a map";
  return "nothing";
}

}  // namespace

std::shared_ptr<SampleTexture> makeRasterTexture(const cv::Mat& grey, double pixel_size) {
  return std::make_shared<RasterTexture>(grey, pixel_size);
}

std::shared_ptr<SampleTexture> loadRasterTexture(const std::string& path, double pixel_size) {
  checkPixelSize(pixel_size, "texture '" + path + "'");
  cv::Mat img = readInputImage(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE, "texture");
  if (img.depth() == CV_16U) {
    img.convertTo(img, CV_32F, 1.0 / 65535.0);
  } else if (img.depth() != CV_8U) {
    img.convertTo(img, CV_32F);
  }
  return makeRasterTexture(img, pixel_size);
}

namespace {

// OpenCV's detectors: findChessboardCorners(SB) throws below 3 inner corners either way; findCirclesGrid
// needs 2 centres either way (1 x N is never found).
int minPatternSide(PatternSpec::Type type) {
  return type == PatternSpec::Type::kChessboard ? 3 : 2;
}

std::string sideRange(PatternSpec::Type type) {
  return "[" + std::to_string(minPatternSide(type)) + ", 200] (" +
         (type == PatternSpec::Type::kChessboard ? "inner corners of a chessboard" : "circle centres") + ")";
}

}  // namespace

void PatternSpec::validate() const {
  const int lo = minPatternSide(type);
  if (cols < lo || cols > 200)
    throw Error("pattern: cols must be an integer in " + sideRange(type) + ", got " + std::to_string(cols));
  if (rows < lo || rows > 200)
    throw Error("pattern: rows must be an integer in " + sideRange(type) + ", got " + std::to_string(rows));
  if (!(spacing > 0) || !std::isfinite(spacing)) {
    std::ostringstream s;
    s << "pattern: spacing must be a positive number of metres, got " << spacing;
    throw Error(s.str());
  }
}

PatternSpec loadPatternSpec(const std::string& path) {
  const std::string who = "pattern file '" + path + "'";
  const std::string text = readInputFile(path, kMaxTextFileBytes, "pattern");
  YAML::Node root;
  try {
    root = loadSingleYamlDocument(text, who);
  } catch (const YAML::Exception& e) {
    throw Error(who + ": not valid YAML at line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
  if (!root.IsMap()) throw Error(who + ": expected a map with keys type, cols, rows, spacing");
  for (const auto& kv : root) {
    if (!kv.first.IsScalar())
      throw Error(who + ": expected keys type, cols, rows, spacing, got " + nodeText(kv.first));
    const std::string key = kv.first.Scalar();
    if (key != "type" && key != "cols" && key != "rows" && key != "spacing")
      throw Error(who + ": unknown key '" + echoed(key) + "' (expected type, cols, rows, spacing)");
  }
  auto need = [&](const char* key) {
    const YAML::Node n = root[key];
    if (!n) throw Error(who + ": missing key '" + key + "'");
    if (!n.IsScalar()) throw Error(who + ": key '" + key + "': expected a scalar, got " + nodeText(n));
    return n;
  };
  PatternSpec spec;
  const std::string type = need("type").Scalar();
  if (type == "chessboard") {
    spec.type = PatternSpec::Type::kChessboard;
  } else if (type == "circles") {
    spec.type = PatternSpec::Type::kCircles;
  } else {
    throw Error(who + ": key 'type': expected chessboard or circles, got '" + echoed(type) + "'");
  }
  auto integer = [&](const char* key) {
    const YAML::Node n = need(key);
    int v = 0;
    if (!YAML::convert<int>::decode(n, v))
      throw Error(who + ": key '" + key + "': expected an integer, got " + nodeText(n));
    if (v < minPatternSide(spec.type) || v > 200)
      throw Error(who + ": key '" + key + "': expected an integer in " + sideRange(spec.type) + ", got " +
                  std::to_string(v));
    return v;
  };
  spec.cols = integer("cols");
  spec.rows = integer("rows");
  const YAML::Node s = need("spacing");
  double spacing = 0;
  if (!YAML::convert<double>::decode(s, spacing))
    throw Error(who + ": key 'spacing': expected a number of metres, got " + nodeText(s));
  if (!std::isfinite(spacing))
    throw Error(who + ": key 'spacing': expected a finite number, got " + nodeText(s));
  if (!(spacing > 0))
    throw Error(who + ": key 'spacing': expected a positive number of metres, got " + nodeText(s));
  spec.spacing = spacing;
  return spec;
}

std::vector<cv::Point3d> patternPoints(const PatternSpec& spec) {
  spec.validate();
  std::vector<cv::Point3d> pts;
  pts.reserve(static_cast<size_t>(spec.cols) * spec.rows);
  for (int j = 0; j < spec.rows; ++j)
    for (int i = 0; i < spec.cols; ++i)
      pts.emplace_back((i - (spec.cols - 1) / 2.0) * spec.spacing,
                       -(j - (spec.rows - 1) / 2.0) * spec.spacing, 0.0);
  return pts;
}

std::shared_ptr<SampleTexture> makePatternTexture(const PatternSpec& spec) {
  return std::make_shared<PatternTexture>(spec);
}

}  // namespace semvs
