#pragma once
// Partial pose (X, Y, theta_z) of a frontal planar sample from the registered template (Cui & Marchand,
// "Visual tracking and pose estimation in SEM", partial pose estimation by image registration): under the
// parallel projection u = K Pi cMo oX, depth does not move a point, so the pose the images tell is the
// translation in the image plane and the rotation about the optical axis. Points of the template grid are
// put on the sample plane from the first frame (where the sample pose is `reference`), and
//   r = argmin sum_i |u_i(r) - w(x_i, p)|^2,   r = (X, Y, theta_z),  cX_i = Rz(theta_z) oX_i + (X, Y, Z)
// is solved by Gauss-Newton with the camera's analytic Jacobian (distortion included). The covariance of r
// carries the tracker's covariance of p through the fit, plus the fit's own residual.

#include "semvs/camera/parallel_projection.hpp"

#include <Eigen/Core>

#include <string>
#include <vector>

namespace semvs {

struct TemplateWarp;
struct TrackResult;

struct PartialPose {
  double X = 0, Y = 0;     // metres, sample origin in the SEM frame (cMo translation x, y)
  double theta_z_deg = 0;  // degrees, rotation about the optical axis (atan2(cRo(1,0), cRo(0,0)))
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of (X m, Y m, theta_z deg)
  double rms_px = 0;                                     // rms of the fit over the grid points
  int iterations = 0;
  bool converged = false;
  std::string summary() const;
};

struct PartialPoseOptions {
  int grid = 5;  // grid x grid points over the template (corners included)
  int max_iterations = 20;
  double tolerance_px = 1e-7;  // a step moving every point less than this ends the fit
  void validate() const;       // throws semvs::Error naming the bad field
};

class PartialPoseEstimator {
 public:
  // camera: the SEM's parallel projection; c0 and size: the template's centre (first-frame pixels) and its
  // width and height (TemplateTracker::templateCentre(), templateRect()); reference: the sample's pose in
  // the first frame (its covariance is ignored).
  PartialPoseEstimator(const ParallelProjection& camera, const Eigen::Vector2d& c0,
                       const Eigen::Vector2d& size, const PartialPose& reference = {},
                       const PartialPoseOptions& options = {});

  // The pose for a warp and its covariance (5x5 in TrackResult's order; only theta, tx, ty are used).
  PartialPose estimate(const TemplateWarp& warp, const Eigen::Matrix<double, 5, 5>& warp_covariance) const;
  PartialPose estimate(const TrackResult& result) const;

  // The grid points on the sample (metres, object frame, z = 0) and in the first frame (pixels, relative to
  // c0).
  const std::vector<Eigen::Vector2d>& objectPoints() const { return object_; }
  const std::vector<Eigen::Vector2d>& templatePoints() const { return template_; }

 private:
  ParallelProjection camera_;
  Eigen::Vector2d c0_;
  PartialPose reference_;
  PartialPoseOptions options_;
  std::vector<Eigen::Vector2d> object_, template_;
};

}  // namespace semvs
