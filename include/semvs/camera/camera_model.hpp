#pragma once
// The one camera model of the library (docs/camera.md): a projection kind, the intrinsics px, py, u0, v0,
// the SEM distortion of distortion.hpp and the size of the image it describes. Projection and Jacobians are
// those of ParallelProjection and PerspectiveProjection, to which it delegates.
//   parallel:    u = u0 + px cX,      v = v0 + py cY       px, py in pixels per metre
//   perspective: u = u0 + px cX/cZ,   v = v0 + py cY/cZ    px, py in pixels (ViSP's convention)
// then the distortion; u is the column of a pixel centre (as ViSP's vpMeterPixelConversion).

#include "semvs/camera/distortion.hpp"
#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"

#include <Eigen/Core>

#include <string>

namespace semvs {

enum class CameraModelKind { kParallel, kPerspective };
const char* toString(CameraModelKind kind);  // "parallel" | "perspective"
// Throws semvs::Error naming the accepted words.
CameraModelKind parseCameraModelKind(const std::string& text);

struct CameraModel {
  CameraModelKind kind = CameraModelKind::kParallel;
  double px = 1, py = 1, u0 = 0, v0 = 0;
  Distortion distortion;
  unsigned width = 0, height = 0;  // pixels

  // Throws semvs::Error naming the bad field: px, py positive and finite, u0, v0 and the distortion terms
  // finite, width and height at least 1.
  void validate() const;

  // The projection of this kind; the other one throws semvs::Error.
  ParallelProjection parallel() const;
  PerspectiveProjection perspective() const;

  // Pixel coordinates of a point in the camera frame (metres; cZ > 0 for perspective).
  Eigen::Vector2d project(const Eigen::Vector3d& cX) const;
  // With the Jacobians of ParallelProjection::project (any pointer may be null).
  Eigen::Vector2d project(const Eigen::Vector3d& cX, Eigen::Matrix<double, 2, 3>* dPoint,
                          Eigen::Matrix<double, 2, 6>* dPose, Eigen::Matrix<double, 2, 4>* dIntrinsics,
                          Eigen::Matrix<double, 2, 4>* dDistortion) const;
  // Distortion removed: metric (cX, cY) for parallel, normalized (cX/cZ, cY/cZ) for perspective.
  Eigen::Vector2d backProject(const Eigen::Vector2d& uv) const;

  // The same camera on level `level` >= 0 of a cv::pyrDown pyramid: a level-L pixel centre j sits at 2^L j
  // on level 0 (pyrDown keeps the even samples of its blur), the size is halved rounding up each level, and
  // the distortion is rescaled so that it bends the same rays.
  CameraModel atLevel(int level) const;

  // One line: kind, size, intrinsics with their unit, distortion.
  std::string toString() const;
};

}  // namespace semvs
