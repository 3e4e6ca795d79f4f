#pragma once
// Perspective projection, for an SEM at low magnification or an optical microscope:
//   x = cX / cZ, y = cY / cZ,  u = u0 + px x,  v = v0 + py y  (then the distortion of distortion.hpp)
// px, py in pixels (ViSP's convention: focal length over pixel size).

#include "semvs/camera/distortion.hpp"

#include <visp3/core/vpCameraParameters.h>

#include <Eigen/Core>

namespace semvs {

class PerspectiveProjection {
 public:
  static constexpr int kNumIntrinsics = 4;  // px, py, u0, v0
  static const char* intrinsicName(int i);

  PerspectiveProjection() = default;
  PerspectiveProjection(double px, double py, double u0, double v0, Distortion distortion = {});

  double px() const { return px_; }
  double py() const { return py_; }
  double u0() const { return u0_; }
  double v0() const { return v0_; }
  const Distortion& distortion() const { return distortion_; }
  void setDistortion(const Distortion& d) { distortion_ = d; }
  Eigen::Vector4d intrinsics() const { return {px_, py_, u0_, v0_}; }

  // Pixel coordinates of a point in the camera frame (cZ > 0).
  Eigen::Vector2d project(const Eigen::Vector3d& cX) const;
  // Normalized coordinates (x, y) = (cX/cZ, cY/cZ) of a pixel, distortion removed.
  Eigen::Vector2d backProject(const Eigen::Vector2d& uv) const;

  // Same Jacobian conventions as ParallelProjection::project.
  Eigen::Vector2d project(const Eigen::Vector3d& cX, Eigen::Matrix<double, 2, 3>* dPoint,
                          Eigen::Matrix<double, 2, 6>* dPose, Eigen::Matrix<double, 2, 4>* dIntrinsics,
                          Eigen::Matrix<double, 2, 4>* dDistortion) const;

  // ViSP's perspective model without distortion. Throws semvs::Error if this model has skew or spiral
  // terms, which ViSP cannot represent.
  vpCameraParameters toVisp() const;
  // With radial distortion as ViSP's kud (u = u0 + px x (1 + kud (x^2 + y^2))); exact when px == py.
  vpCameraParameters toVispWithDistortion() const;
  static PerspectiveProjection fromVisp(const vpCameraParameters& cam);

 private:
  double px_ = 1, py_ = 1, u0_ = 0, v0_ = 0;
  Distortion distortion_;
};

}  // namespace semvs
