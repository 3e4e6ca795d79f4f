#include "semvs/camera/parallel_projection.hpp"

#include "semvs/core/status.hpp"

#include <cmath>
#include <string>

namespace semvs {

const char* ParallelProjection::intrinsicName(int i) {
  static const char* names[] = {"px", "py", "u0", "v0"};
  return (i >= 0 && i < kNumIntrinsics) ? names[i] : "?";
}

ParallelProjection::ParallelProjection(double px, double py, double u0, double v0, Distortion distortion)
    : px_(px), py_(py), u0_(u0), v0_(v0), distortion_(distortion) {
  if (!(px > 0) || !(py > 0) || !std::isfinite(px) || !std::isfinite(py))
    throw Error("ParallelProjection: px and py must be positive pixels per metre, got px=" +
                std::to_string(px) + " py=" + std::to_string(py));
}

Eigen::Vector2d ParallelProjection::project(const Eigen::Vector3d& cX) const {
  const Eigen::Vector2d d = distortion_.apply({px_ * cX.x(), py_ * cX.y()});
  return {u0_ + d.x(), v0_ + d.y()};
}

Eigen::Vector2d ParallelProjection::backProject(const Eigen::Vector2d& uv) const {
  Eigen::Vector2d ab;
  distortion_.remove({uv.x() - u0_, uv.y() - v0_}, &ab);
  return {ab.x() / px_, ab.y() / py_};
}

Eigen::Vector2d ParallelProjection::project(const Eigen::Vector3d& cX, Eigen::Matrix<double, 2, 3>* dPoint,
                                            Eigen::Matrix<double, 2, 6>* dPose,
                                            Eigen::Matrix<double, 2, 4>* dIntrinsics,
                                            Eigen::Matrix<double, 2, 4>* dDistortion) const {
  const Eigen::Vector2d ab(px_ * cX.x(), py_ * cX.y());
  const Eigen::Vector2d d = distortion_.apply(ab);
  const Eigen::Matrix2d Jd = distortion_.jacobianOffsets(ab);
  Eigen::Matrix<double, 2, 3> Jp;
  Jp << Jd(0, 0) * px_, Jd(0, 1) * py_, 0, Jd(1, 0) * px_, Jd(1, 1) * py_, 0;
  if (dPoint) *dPoint = Jp;
  if (dPose) *dPose = Jp * pointJacobianLeftPerturbation(cX);
  if (dIntrinsics) {
    *dIntrinsics << Jd(0, 0) * cX.x(), Jd(0, 1) * cX.y(), 1, 0, Jd(1, 0) * cX.x(), Jd(1, 1) * cX.y(), 0, 1;
  }
  if (dDistortion) *dDistortion = distortion_.jacobianParameters(ab);
  return {u0_ + d.x(), v0_ + d.y()};
}

Eigen::Matrix<double, 3, 6> pointJacobianLeftPerturbation(const Eigen::Vector3d& X) {
  Eigen::Matrix<double, 3, 6> J;
  J << 1, 0, 0, 0, X.z(), -X.y(),  //
      0, 1, 0, -X.z(), 0, X.x(),   //
      0, 0, 1, X.y(), -X.x(), 0;
  return J;
}

}  // namespace semvs
