#include "semvs/calibration/pattern_detection.hpp"

#include "semvs/calibration/grid_sanity.hpp"
#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>

namespace semvs {

void DetectionOptions::validate() const {
  if (subpixel_half_window < 0) throw Error("DetectionOptions: subpixel_half_window must be >= 0");
}

std::vector<Eigen::Vector2d> canonicalPatternOrder(const std::vector<Eigen::Vector2d>& p, int cols,
                                                   int rows) {
  if (static_cast<int>(p.size()) != cols * rows)
    throw Error("canonicalPatternOrder: point count is not cols x rows");
  // Candidate orderings: new (j, i) -> old index. Rectangular grids keep their row length (4 maps); square
  // grids may also be transposed (8 maps).
  using Map = std::function<int(int, int)>;
  std::vector<Map> maps = {
      [&](int j, int i) { return j * cols + i; },
      [&](int j, int i) { return (rows - 1 - j) * cols + (cols - 1 - i); },
      [&](int j, int i) { return (rows - 1 - j) * cols + i; },
      [&](int j, int i) { return j * cols + (cols - 1 - i); },
  };
  if (cols == rows) {
    const int n = cols;
    maps.push_back([n](int j, int i) { return i * n + j; });
    maps.push_back([n](int j, int i) { return (n - 1 - i) * n + (n - 1 - j); });
    maps.push_back([n](int j, int i) { return (n - 1 - i) * n + j; });
    maps.push_back([n](int j, int i) { return i * n + (n - 1 - j); });
  }
  int best = 0;
  double best_score = -std::numeric_limits<double>::infinity();
  for (size_t m = 0; m < maps.size(); ++m) {
    Eigen::Vector2d row = Eigen::Vector2d::Zero(), col = Eigen::Vector2d::Zero();
    for (int j = 0; j < rows; ++j) row += p[maps[m](j, cols - 1)] - p[maps[m](j, 0)];
    for (int i = 0; i < cols; ++i) col += p[maps[m](rows - 1, i)] - p[maps[m](0, i)];
    const double cross = row.x() * col.y() - row.y() * col.x();
    if (cross <= 0 || row.norm() == 0) continue;  // mirrored
    const double score = row.x() / row.norm();    // cosine of the rows' angle to +u
    if (score > best_score) {
      best_score = score;
      best = static_cast<int>(m);
    }
  }
  std::vector<Eigen::Vector2d> out;
  out.reserve(p.size());
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) out.push_back(p[maps[best](j, i)]);
  return out;
}

namespace {

cv::Mat toGrey8(const cv::Mat& image) {
  cv::Mat g = image;
  if (g.channels() == 3) cv::cvtColor(g, g, cv::COLOR_BGR2GRAY);
  if (g.channels() == 4) cv::cvtColor(g, g, cv::COLOR_BGRA2GRAY);
  if (g.channels() == 2) cv::extractChannel(g, g, 0);  // grey and alpha (a TIFF may decode so)
  if (g.depth() != CV_8U) {
    cv::Mat n;
    cv::normalize(g, n, 0, 255, cv::NORM_MINMAX, CV_8U);
    g = n;
  }
  return g;
}

std::vector<Eigen::Vector2d> toEigen(const std::vector<cv::Point2f>& v) {
  std::vector<Eigen::Vector2d> out;
  for (const auto& p : v) out.emplace_back(p.x, p.y);
  return out;
}

PatternDetection detectPatternOrThrow(const cv::Mat& image, const PatternSpec& spec,
                                      const DetectionOptions& options) {
  PatternDetection d;
  if (image.empty()) {
    d.reason = "empty image";
    return d;
  }
  d.width = image.cols;
  d.height = image.rows;
  const cv::Mat grey = toGrey8(image);
  const cv::Size size(spec.cols, spec.rows);
  std::vector<cv::Point2f> pts;
  if (spec.type == PatternSpec::Type::kChessboard) {
    // The sector-based detector costs about 0.15 s on 1024x768: run it on the image halved (a quarter of the
    // time) when the squares stay large enough there, then on the full image if that fails, the exhaustive
    // search last. CALIB_CB_ACCURACY is not used (it triples the time): cornerSubPix on the full image
    // below refines the corners in any case.
    bool found = false;
    if (grey.cols >= 640 && grey.rows >= 480) {
      cv::Mat half;
      cv::pyrDown(grey, half);
      if (cv::findChessboardCornersSB(half, size, pts, 0)) {
        for (auto& q : pts) q *= 2.0f;  // pyrDown keeps the even pixels: half-size x is full-size 2x
        double dmin = std::numeric_limits<double>::infinity();
        for (size_t k = 0; k + 1 < pts.size(); ++k)
          if ((k + 1) % spec.cols != 0) dmin = std::min(dmin, double(cv::norm(pts[k + 1] - pts[k])));
        found = dmin >= 16;  // squares of >= 8 px at half size: the corners are well localised
      }
    }
    if (!found) found = cv::findChessboardCornersSB(grey, size, pts, 0);
    if (!found) found = cv::findChessboardCornersSB(grey, size, pts, cv::CALIB_CB_EXHAUSTIVE);
    if (!found) {
      d.reason = "pattern not found (a " + std::to_string(spec.cols) + "x" + std::to_string(spec.rows) +
                 " chessboard of inner corners)";
      return d;
    }
    int half = options.subpixel_half_window;
    if (half == 0) {
      double dmin = std::numeric_limits<double>::infinity();
      for (int j = 0; j < spec.rows; ++j)
        for (int i = 0; i + 1 < spec.cols; ++i)
          dmin = std::min(dmin, double(cv::norm(pts[j * spec.cols + i + 1] - pts[j * spec.cols + i])));
      half = std::clamp(static_cast<int>(dmin / 4), 2, 15);
    }
    cv::cornerSubPix(grey, pts, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));
  } else {
    cv::SimpleBlobDetector::Params bp;
    bp.minArea = 8;
    bp.maxArea = static_cast<float>(0.5 * grey.total() / (spec.cols * spec.rows));
    bp.minDistBetweenBlobs = 2;
    const cv::Ptr<cv::FeatureDetector> dark = cv::SimpleBlobDetector::create(bp);
    bool ok = cv::findCirclesGrid(grey, size, pts, cv::CALIB_CB_SYMMETRIC_GRID, dark);
    if (!ok && options.try_inverted) {
      cv::Mat inv = 255 - grey;
      ok = cv::findCirclesGrid(inv, size, pts, cv::CALIB_CB_SYMMETRIC_GRID, dark);
    }
    if (!ok) {
      d.reason = "pattern not found (a " + std::to_string(spec.cols) + "x" + std::to_string(spec.rows) +
                 " symmetric circle grid)";
      return d;
    }
  }
  d.points = canonicalPatternOrder(toEigen(pts), spec.cols, spec.rows);
  if (options.check_grid) {
    const GridSanity sanity = checkGridSanity(grey, d.points, spec.cols, spec.rows,
                                              spec.type == PatternSpec::Type::kChessboard);
    if (!sanity.ok) {
      d.reason = sanity.reason;
      return d;
    }
  }
  d.found = true;
  return d;
}

}  // namespace

PatternDetection detectPattern(const cv::Mat& image, const PatternSpec& spec,
                               const DetectionOptions& options) {
  options.validate();
  try {
    return detectPatternOrThrow(image, spec, options);
  } catch (const cv::Exception& e) {
    // OpenCV's what() spans lines (file, line, the failed check); the view's reason is one line.
    PatternDetection d;
    d.width = image.cols;
    d.height = image.rows;
    d.reason = "detection failed (OpenCV: " + echoed(e.err.empty() ? e.msg : e.err, 160) + ")";
    return d;
  }
}

PatternDetection detectPatternInFile(const std::string& path, const PatternSpec& spec,
                                     const DetectionOptions& options) {
  const cv::Mat image = readInputImage(path, cv::IMREAD_UNCHANGED, "image");
  return detectPattern(image, spec, options);
}

}  // namespace semvs
