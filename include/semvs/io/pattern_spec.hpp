#pragma once
// The calibration pattern file: what the simulator renders (makePatternTexture) and what the calibration
// detects and models (pattern_detection.hpp). Both read it from here, so neither knows the other.

#include <opencv2/core/types.hpp>

#include <string>
#include <vector>

namespace semvs {

struct PatternSpec {
  enum class Type { kChessboard, kCircles } type = Type::kChessboard;
  int cols = 9;  // inner corners (chessboard) or circle centres
  int rows = 7;
  double spacing = 5e-6;  // metres
  // Throws semvs::Error naming the field if a value is out of range.
  void validate() const;
};
// Loads {type: chessboard|circles, cols, rows, spacing}; throws semvs::Error naming the file and key.
PatternSpec loadPatternSpec(const std::string& path);
// Object points of the pattern (inner corners or circle centres) in the sample frame, metres, row-major
// from the top-left as the image shows it at pose zero: point (i, j) (column i, row j) is at
// sX = (i - (cols - 1) / 2) spacing, sY = -(j - (rows - 1) / 2) spacing, z = 0.
std::vector<cv::Point3d> patternPoints(const PatternSpec& spec);

}  // namespace semvs
