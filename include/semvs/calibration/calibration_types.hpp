#pragma once
// The data a calibration works on: the pattern's object points (metres, on the plane z = 0 of the pattern
// frame o) and, per view, the detected image points in the same order (pixels). Independent of how the
// points were found, so that synthetic point sets and detections go through the same solver.

#include "semvs/camera/camera_model.hpp"  // CameraModelKind, toString, parseCameraModelKind

#include <Eigen/Core>

#include <string>
#include <vector>

namespace semvs {

enum class DistortionModel { kNone, kRadial, kFull };  // full = radial k, skew, spiral s1 and s2

const char* toString(DistortionModel model);  // "none" | "radial" | "full"
// Throws semvs::Error naming the accepted words.
DistortionModel parseDistortionModel(const std::string& text);

struct CalibrationView {
  std::string name;                     // image file or any label, reported back
  std::vector<Eigen::Vector2d> points;  // pixels, one per object point when used
  bool used = true;                     // false: the view is reported but takes no part
  std::string reason;                   // why it is not used ("pattern not found", ...)
};

struct CalibrationProblem {
  std::vector<Eigen::Vector3d> object_points;  // metres, z = 0, centred on the pattern origin
  std::vector<CalibrationView> views;
  unsigned width = 0, height = 0;  // image size in pixels

  int usedViewCount() const;
  // Throws semvs::Error when the problem cannot be calibrated: no image size, fewer than 4 object points,
  // a used view whose point count differs from the object points, non-finite values, or fewer than
  // `min_views` used views (the message lists why each unused view was left out).
  void validate(int min_views = 3) const;
};

}  // namespace semvs
