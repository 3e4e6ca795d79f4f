#pragma once
// Finding the calibration pattern in an image: chessboards with OpenCV's sector-based detector
// (findChessboardCornersSB) refined by cornerSubPix, symmetric circle grids with findCirclesGrid. The points
// come back in the order of patternPoints() (row-major, first row at +Y of the pattern), made canonical so
// that every view of one pattern uses the same correspondence: of the orderings the pattern's symmetry
// allows, the one whose rows run along +u (within +-90 deg; +-45 deg for square patterns) and that is
// right-handed in the image (rows along +u, columns along +v at pose zero, docs/frames.md).

#include "semvs/io/pattern_spec.hpp"

#include <opencv2/core/mat.hpp>

#include <Eigen/Core>

#include <string>
#include <vector>

namespace semvs {

struct DetectionOptions {
  // Chessboard: half size of cornerSubPix's window in pixels; 0 picks a quarter of the smallest corner
  // spacing found, clamped to [2, 15].
  int subpixel_half_window = 0;
  // Circles: also try the inverted image (light circles on a dark background).
  bool try_inverted = true;
  // Refuse a grid that does not fit the board (calibration/grid_sanity.hpp): found stays false, the reason
  // says why.
  bool check_grid = true;
  void validate() const;  // throws semvs::Error
};

struct PatternDetection {
  bool found = false;
  std::string reason;                   // why not ("unreadable image", "pattern not found", ...)
  std::vector<Eigen::Vector2d> points;  // pixels, in patternPoints() order
  unsigned width = 0, height = 0;       // image size
};

// Any depth or channel count; converted to 8-bit grey.
PatternDetection detectPattern(const cv::Mat& image, const PatternSpec& spec,
                               const DetectionOptions& options = {});
// Reads the file first (io/input_file.hpp: a regular file, its header at most kMaxInputImagePixels); a file
// that is not a readable image throws semvs::Error naming it: it is a mistake, not a view without the
// pattern.
PatternDetection detectPatternInFile(const std::string& path, const PatternSpec& spec,
                                     const DetectionOptions& options = {});

// The canonical ordering described above, applied to points found in row-major order of a cols x rows grid.
std::vector<Eigen::Vector2d> canonicalPatternOrder(const std::vector<Eigen::Vector2d>& points, int cols,
                                                   int rows);

}  // namespace semvs
