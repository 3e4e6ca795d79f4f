#pragma once
// Parallel (orthographic) projection of an SEM at about 500x and above (Cui & Marchand):
//   u = u0 + px cX,  v = v0 + py cY  (then the distortion of distortion.hpp)
// px, py in pixels per metre; depth cZ does not move a point in the image. u0, v0 cannot be told apart
// from a translation of the sample under this model; they fix the centre of the distortion.

#include "semvs/camera/distortion.hpp"

#include <Eigen/Core>

namespace semvs {

class ParallelProjection {
 public:
  static constexpr int kNumIntrinsics = 4;  // px, py, u0, v0
  static const char* intrinsicName(int i);  // "px", "py", "u0", "v0"

  ParallelProjection() = default;
  ParallelProjection(double px, double py, double u0 = 0, double v0 = 0, Distortion distortion = {});

  double px() const { return px_; }
  double py() const { return py_; }
  double u0() const { return u0_; }
  double v0() const { return v0_; }
  const Distortion& distortion() const { return distortion_; }
  void setDistortion(const Distortion& d) { distortion_ = d; }
  Eigen::Vector4d intrinsics() const { return {px_, py_, u0_, v0_}; }

  // Pixel coordinates of a point given in the SEM (camera) frame, metres.
  Eigen::Vector2d project(const Eigen::Vector3d& cX) const;
  // Metric image coordinates (x = cX, y = cY) of a pixel, distortion removed.
  Eigen::Vector2d backProject(const Eigen::Vector2d& uv) const;

  // Jacobians of (u, v) at cX; any pointer may be null.
  //   dPoint: d(u,v)/d(cX)                                  2x3
  //   dPose:  d(u,v)/d(t, theta u) for cMo <- exp([t, theta u]) cMo, t and theta u in the camera frame  2x6
  //   dIntrinsics: d(u,v)/d(px, py, u0, v0)                  2x4
  //   dDistortion: d(u,v)/d(k, skew, s1, s2)                 2x4
  Eigen::Vector2d project(const Eigen::Vector3d& cX, Eigen::Matrix<double, 2, 3>* dPoint,
                          Eigen::Matrix<double, 2, 6>* dPose, Eigen::Matrix<double, 2, 4>* dIntrinsics,
                          Eigen::Matrix<double, 2, 4>* dDistortion) const;

 private:
  double px_ = 1, py_ = 1, u0_ = 0, v0_ = 0;
  Distortion distortion_;
};

// d(cX)/d(t, theta u) for a left perturbation of the pose: [I, -[cX]x].
Eigen::Matrix<double, 3, 6> pointJacobianLeftPerturbation(const Eigen::Vector3d& cX);

}  // namespace semvs
