#include "semvs/tracking/partial_pose.hpp"

#include "semvs/core/status.hpp"
#include "semvs/tracking/template_tracker.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include <cmath>
#include <sstream>

namespace semvs {

namespace {

constexpr double kDeg = M_PI / 180;
constexpr double kMicro = 1e-6;  // X, Y are solved in micrometres: columns of one magnitude

Eigen::Matrix2d rotation(double theta) {
  const double c = std::cos(theta), s = std::sin(theta);
  return (Eigen::Matrix2d() << c, -s, s, c).finished();
}

Eigen::Matrix2d rotationDerivative(double theta) {
  const double c = std::cos(theta), s = std::sin(theta);
  return (Eigen::Matrix2d() << -s, -c, c, -s).finished();
}

}  // namespace

void PartialPoseOptions::validate() const {
  if (grid < 2 || grid > 64) throw Error("PartialPoseOptions.grid: must be in [2, 64]");
  if (max_iterations < 1 || max_iterations > 1000)
    throw Error("PartialPoseOptions.max_iterations: must be in [1, 1000]");
  if (!(tolerance_px > 0 && tolerance_px < 1))
    throw Error("PartialPoseOptions.tolerance_px: must be in (0, 1)");
}

std::string PartialPose::summary() const {
  std::ostringstream out;
  out << "X " << X * 1e6 << " um, Y " << Y * 1e6 << " um, theta_z " << theta_z_deg << " deg (std "
      << std::sqrt(covariance(0, 0)) * 1e9 << " nm, " << std::sqrt(covariance(1, 1)) * 1e9 << " nm, "
      << std::sqrt(covariance(2, 2)) << " deg), fit rms " << rms_px << " px, " << iterations << " iterations"
      << (converged ? "" : ", not converged");
  return out.str();
}

PartialPoseEstimator::PartialPoseEstimator(const ParallelProjection& camera, const Eigen::Vector2d& c0,
                                           const Eigen::Vector2d& size, const PartialPose& reference,
                                           const PartialPoseOptions& options)
    : camera_(camera), c0_(c0), reference_(reference), options_(options) {
  options.validate();
  if (!(size.x() >= 1 && size.y() >= 1))
    throw Error("PartialPoseEstimator: the template size must be >= 1 px");
  if (!(camera.px() > 0 && camera.py() > 0))
    throw Error("PartialPoseEstimator: camera px, py must be positive");
  const Eigen::Matrix2d Rt = rotation(-reference.theta_z_deg * kDeg);
  const Eigen::Vector2d t0(reference.X, reference.Y);
  for (int i = 0; i < options.grid; ++i)
    for (int j = 0; j < options.grid; ++j) {
      const Eigen::Vector2d x((j / (options.grid - 1.0) - 0.5) * (size.x() - 1),
                              (i / (options.grid - 1.0) - 0.5) * (size.y() - 1));
      template_.push_back(x);
      object_.push_back(Rt * (camera.backProject(c0 + x) - t0));
    }
}

PartialPose PartialPoseEstimator::estimate(const TrackResult& result) const {
  return estimate(result.warp, result.covariance);
}

PartialPose PartialPoseEstimator::estimate(const TemplateWarp& warp,
                                           const Eigen::Matrix<double, 5, 5>& warp_covariance) const {
  const int n = static_cast<int>(object_.size());
  Eigen::VectorXd observed(2 * n);
  for (int i = 0; i < n; ++i) observed.segment<2>(2 * i) = warp.map(c0_, template_[i]);

  // Start: the warp's angle, and the translation that puts the grid's centre point where it was seen.
  double theta = reference_.theta_z_deg * kDeg + warp.theta;
  const Eigen::Vector2d centre = camera_.backProject(warp.map(c0_, Eigen::Vector2d::Zero()));
  const Eigen::Vector2d centre_object =
      rotation(-reference_.theta_z_deg * kDeg) *
      (camera_.backProject(c0_) - Eigen::Vector2d(reference_.X, reference_.Y));
  Eigen::Vector3d r;  // X, Y in micrometres, theta in radians
  r.head<2>() = (centre - rotation(theta) * centre_object) / kMicro;
  r(2) = theta;

  Eigen::MatrixXd J(2 * n, 3);
  Eigen::VectorXd e(2 * n);
  PartialPose pose;
  auto evaluate = [&](const Eigen::Vector3d& q) {
    const Eigen::Matrix2d R = rotation(q(2)), dR = rotationDerivative(q(2));
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d xy = R * object_[i] + q.head<2>() * kMicro;
      Eigen::Matrix<double, 2, 3> dPoint;
      const Eigen::Vector2d u =
          camera_.project(Eigen::Vector3d(xy.x(), xy.y(), 1.0), &dPoint, nullptr, nullptr, nullptr);
      e.segment<2>(2 * i) = u - observed.segment<2>(2 * i);
      J.block<2, 2>(2 * i, 0) = dPoint.leftCols<2>() * kMicro;
      J.block<2, 1>(2 * i, 2) = dPoint.leftCols<2>() * (dR * object_[i]);
    }
  };
  for (pose.iterations = 0; pose.iterations < options_.max_iterations;) {
    evaluate(r);
    const Eigen::Vector3d d = (J.transpose() * J).ldlt().solve(-J.transpose() * e);
    r += d;
    ++pose.iterations;
    if ((J * d).cwiseAbs().maxCoeff() < options_.tolerance_px) {
      pose.converged = true;
      break;
    }
  }
  evaluate(r);
  const Eigen::Matrix3d JtJinv = (J.transpose() * J).ldlt().solve(Eigen::Matrix3d::Identity());
  const double s2 = n > 2 ? e.squaredNorm() / (2 * n - 3) : 0;
  pose.rms_px = std::sqrt(e.squaredNorm() / n);

  // The warp's covariance through the grid points (d observed / d(theta, tx, ty)) and the fit (A).
  Eigen::MatrixXd D(2 * n, 3);
  const Eigen::Matrix2d dRw = warp.scale * rotationDerivative(warp.theta);
  for (int i = 0; i < n; ++i) {
    D.block<2, 1>(2 * i, 0) = dRw * template_[i];
    D.block<2, 2>(2 * i, 1).setIdentity();
  }
  const Eigen::MatrixXd A = JtJinv * J.transpose();
  const Eigen::MatrixXd AD = A * D;
  Eigen::Matrix3d cov = AD * warp_covariance.topLeftCorner<3, 3>() * AD.transpose() + s2 * JtJinv;
  const Eigen::Vector3d unit(kMicro, kMicro, 1 / kDeg);  // to metres, metres, degrees
  pose.covariance = unit.asDiagonal() * cov * unit.asDiagonal();
  pose.X = r(0) * kMicro;
  pose.Y = r(1) * kMicro;
  pose.theta_z_deg = r(2) / kDeg;
  return pose;
}

}  // namespace semvs
