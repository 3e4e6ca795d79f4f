#include "semvs/calibration/grid_sanity.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/calib3d.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace semvs {
namespace {

constexpr double kMaxOffsetSquares = 0.25;  // a corner further from its node is nearer another feature
constexpr double kCornerScore = 0.5;        // midway between an edge or flat area (0) and an X junction (1)
constexpr double kMinContrastToNoise = 8;   // puts kCornerScore 4 noise std from both hypotheses
constexpr int kSamplesPerSide = 8;          // grey samples per side of a square's inner half

// Grid coordinates (column i, row j of the corners) to pixels, fitted to the detection.
struct GridMap {
  Eigen::Matrix3d H;
  Eigen::Vector2d toImage(double i, double j) const {
    const Eigen::Vector3d h = H * Eigen::Vector3d(i, j, 1);
    return h.head<2>() / h.z();
  }
  Eigen::Vector2d toGrid(const Eigen::Vector2d& p) const {
    const Eigen::Vector3d h = H.inverse() * Eigen::Vector3d(p.x(), p.y(), 1);
    return h.head<2>() / h.z();
  }
};

GridMap fitGrid(const std::vector<Eigen::Vector2d>& points, int cols, int rows) {
  std::vector<cv::Point2d> grid, image;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      grid.emplace_back(i, j);
      image.emplace_back(points[j * cols + i].x(), points[j * cols + i].y());
    }
  const cv::Mat H = cv::findHomography(grid, image, 0);  // least squares over every corner
  GridMap m;
  if (H.empty()) {
    m.H.setConstant(std::numeric_limits<double>::quiet_NaN());
    return m;
  }
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m.H(r, c) = H.at<double>(r, c);
  return m;
}

// Mean and variance of the grey levels over the inner half of square (c, d), the square between corner
// columns c, c + 1 and rows d, d + 1; NaN when part of it falls outside the image.
struct SquareStats {
  double mean = std::numeric_limits<double>::quiet_NaN();
  double variance = 0;
  bool valid() const { return std::isfinite(mean); }
};

SquareStats squareStats(const cv::Mat& grey, const GridMap& map, int c, int d) {
  SquareStats s;
  double sum = 0, sum2 = 0;
  const int n = kSamplesPerSide;
  for (int b = 0; b < n; ++b)
    for (int a = 0; a < n; ++a) {
      const Eigen::Vector2d p = map.toImage(c + 0.25 + 0.5 * (a + 0.5) / n, d + 0.25 + 0.5 * (b + 0.5) / n);
      if (!(p.x() >= 0 && p.y() >= 0 && p.x() <= grey.cols - 1.0 && p.y() <= grey.rows - 1.0)) return s;
      const int x = std::min(static_cast<int>(p.x()), grey.cols - 2);
      const int y = std::min(static_cast<int>(p.y()), grey.rows - 2);
      const double fx = p.x() - x, fy = p.y() - y;
      const double g = (1 - fy) * ((1 - fx) * grey.at<uchar>(y, x) + fx * grey.at<uchar>(y, x + 1)) +
                       fy * ((1 - fx) * grey.at<uchar>(y + 1, x) + fx * grey.at<uchar>(y + 1, x + 1));
      sum += g;
      sum2 += g * g;
    }
  s.mean = sum / (n * n);
  s.variance = std::max(0.0, sum2 / (n * n) - s.mean * s.mean);
  return s;
}

// The four squares around corner node (i, j): (i-1, j-1), (i, j-1), (i-1, j), (i, j).
struct Node {
  double q00, q10, q01, q11;
  bool valid = false;
  // Signed junction contrast: its sign alternates with i + j on a chessboard.
  double junction() const { return 0.5 * ((q00 + q11) - (q10 + q01)); }
  // Smallest difference across the four sides between neighbouring squares: large only at an X junction.
  double sideContrast() const {
    return std::min({std::abs(q00 - q10), std::abs(q00 - q01), std::abs(q11 - q10), std::abs(q11 - q01)});
  }
};

class SquareGrid {
 public:
  SquareGrid(const cv::Mat& grey, const GridMap& map, int cols, int rows)
      : cols_(cols + 3), c0_(-2), d0_(-2) {
    // Squares c in [-2, cols], d in [-2, rows]: the board's squares and one ring of squares beyond them.
    for (int d = d0_; d <= rows; ++d)
      for (int c = c0_; c <= cols; ++c) stats_.push_back(squareStats(grey, map, c, d));
  }
  const SquareStats& at(int c, int d) const { return stats_[(d - d0_) * cols_ + (c - c0_)]; }
  Node node(int i, int j) const {
    Node n;
    const SquareStats &a = at(i - 1, j - 1), &b = at(i, j - 1), &c = at(i - 1, j), &d = at(i, j);
    if (!a.valid() || !b.valid() || !c.valid() || !d.valid()) return n;
    n.q00 = a.mean, n.q10 = b.mean, n.q01 = c.mean, n.q11 = d.mean;
    n.valid = true;
    return n;
  }

 private:
  int cols_, c0_, d0_;
  std::vector<SquareStats> stats_;
};

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

std::string format(const char* fmt, double a, double b = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, fmt, a, b);
  return buf;
}

// Geometry: the largest offset of a corner from its node on the fitted grid, in squares.
bool checkGeometry(const GridMap& map, const std::vector<Eigen::Vector2d>& points, int cols, int rows,
                   GridSanity* s) {
  int worst = -1;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      const double e = (map.toGrid(points[j * cols + i]) - Eigen::Vector2d(i, j)).norm();
      if (!(e <= s->max_offset_squares)) {
        s->max_offset_squares = std::isfinite(e) ? e : std::numeric_limits<double>::infinity();
        worst = j * cols + i;
      }
    }
  if (s->max_offset_squares <= kMaxOffsetSquares) return true;
  s->ok = false;
  s->reason = "grid rejected: corner (column " + std::to_string(worst % cols + 1) + ", row " +
              std::to_string(worst / cols + 1) + ") is " + format("%.2f", s->max_offset_squares) +
              " squares off the grid fitted to all corners (more than 0.25: not a regular grid)";
  return false;
}

// Contrast: every detected node an X junction, the nodes one square beyond each side not.
void checkContrast(const cv::Mat& grey, const GridMap& map, int cols, int rows, GridSanity* s) {
  const SquareGrid squares(grey, map, cols, rows);
  std::vector<double> junctions;
  double within = 0;
  int inner = 0;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      const Node n = squares.node(i, j);
      if (n.valid) junctions.push_back(std::abs(n.junction()));
    }
  for (int d = 0; d + 1 < rows; ++d)
    for (int c = 0; c + 1 < cols; ++c)
      if (squares.at(c, d).valid()) within += squares.at(c, d).variance, ++inner;
  if (junctions.empty() || inner == 0) return;
  s->contrast = median(junctions);
  // A square mean averages kSamplesPerSide^2 samples; a difference of two has twice the variance.
  s->noise = std::sqrt(2 * within / inner / (kSamplesPerSide * kSamplesPerSide));
  if (!(s->contrast > kMinContrastToNoise * s->noise)) return;
  s->contrast_checked = true;
  const double C = s->contrast;
  int bad = 0, bad_i = 0, bad_j = 0;
  for (int j = 0; j < rows; ++j)
    for (int i = 0; i < cols; ++i) {
      const Node n = squares.node(i, j);
      if (n.valid && n.sideContrast() <= kCornerScore * C) {
        if (bad++ == 0) bad_i = i, bad_j = j;
      }
    }
  if (bad > 0) {
    s->ok = false;
    s->reason = "grid rejected: " + std::to_string(bad) + " of its corners (first at column " +
                std::to_string(bad_i + 1) + ", row " + std::to_string(bad_j + 1) +
                ") are no chessboard corners (the squares around them do not alternate: an edge of the board "
                "taken as a row or column?); check cols and rows";
    return;
  }
  struct Side {
    const char* name;
    int i0, j0, di, dj, n;
  };
  const Side sides[] = {{"before its first row", 0, -1, 1, 0, cols},
                        {"after its last row", 0, rows, 1, 0, cols},
                        {"before its first column", -1, 0, 0, 1, rows},
                        {"after its last column", cols, 0, 0, 1, rows}};
  for (const Side& side : sides) {
    int seen = 0, corners = 0;
    for (int k = 0; k < side.n; ++k) {
      const Node n = squares.node(side.i0 + k * side.di, side.j0 + k * side.dj);
      if (!n.valid) continue;
      ++seen;
      if (n.sideContrast() > kCornerScore * C) ++corners;
    }
    if (seen >= 2 && 2 * corners > seen) {
      s->ok = false;
      s->reason = "grid rejected: the chessboard continues " + std::string(side.name) + " (" +
                  std::to_string(corners) + " of " + std::to_string(seen) +
                  " nodes there are corners too): the board has more inner corners than " +
                  std::to_string(cols) + "x" + std::to_string(rows) + "; check cols and rows";
      return;
    }
  }
}

}  // namespace

GridSanity checkGridSanity(const cv::Mat& grey, const std::vector<Eigen::Vector2d>& points, int cols,
                           int rows, bool chessboard) {
  if (grey.empty() || grey.type() != CV_8UC1) throw Error("checkGridSanity: expected an 8-bit grey image");
  if (cols < 2 || rows < 2 || static_cast<int>(points.size()) != cols * rows)
    throw Error("checkGridSanity: point count is not cols x rows");
  GridSanity s;
  const GridMap map = fitGrid(points, cols, rows);
  if (!checkGeometry(map, points, cols, rows, &s)) return s;
  if (chessboard) checkContrast(grey, map, cols, rows, &s);
  return s;
}

}  // namespace semvs
