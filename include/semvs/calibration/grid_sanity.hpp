#pragma once
// Does a detected grid fit the board the pattern file describes? OpenCV's detectors return the first
// cols x rows grid they can assemble: a sub-grid of a larger board (7x5 asked, 9x6 printed), or a grid that
// takes the board's outer edge for a row of corners (9x7 asked, 9x6 printed). Both calibrate to a wrong
// correspondence. Two checks, on the grid mapped by the homography fitted to its corners
// (docs/calibration.md, "Grid sanity"):
//   geometry: every corner lies within a quarter of a square of its node on the fitted grid (further, it is
//     nearer another node or edge than its own: the grid is not regular);
//   contrast (chessboards): each square's mean grey is read over its inner half. A corner node is an X
//     junction: its four squares differ pairwise across every side, so the smallest of the four differences
//     across its sides, over the board's contrast C, is near 1; on a straight edge or a flat area it is near
//     0. Every detected node must score above 1/2 (the midpoint between the two hypotheses), and the nodes
//     one square beyond each side of the grid must not: there the board must end. A side whose nodes mostly
//     score as corners means the board has more corners than cols x rows.
// The contrast decision is taken only when C exceeds 8 times the noise of the difference of two square means
// (estimated from the spread of the grey levels inside the squares), so that the 1/2 threshold lies 4 noise
// standard deviations from both hypotheses; below that the contrast checks are skipped and said so.

#include <opencv2/core/mat.hpp>

#include <Eigen/Core>

#include <string>
#include <vector>

namespace semvs {

struct GridSanity {
  bool ok = true;
  std::string reason;             // why not, one phrase (for the progress line and the report)
  double max_offset_squares = 0;  // largest corner offset from the fitted grid, in squares
  double contrast = 0;            // C, grey levels (0 when not measured)
  double noise = 0;               // std of a difference of two square means, grey levels
  bool contrast_checked = false;  // false: too little contrast for the noise, or circles
};

// `grey`: 8-bit single channel; `points`: the detection in patternPoints() order (row-major, cols x rows).
GridSanity checkGridSanity(const cv::Mat& grey, const std::vector<Eigen::Vector2d>& points, int cols,
                           int rows, bool chessboard);

}  // namespace semvs
