#include "semvs/camera/perspective_projection.hpp"

#include "semvs/camera/parallel_projection.hpp"
#include "semvs/core/status.hpp"

#include <cmath>
#include <string>

namespace semvs {

const char* PerspectiveProjection::intrinsicName(int i) {
  return ParallelProjection::intrinsicName(i);
}

PerspectiveProjection::PerspectiveProjection(double px, double py, double u0, double v0,
                                             Distortion distortion)
    : px_(px), py_(py), u0_(u0), v0_(v0), distortion_(distortion) {
  if (!(px > 0) || !(py > 0) || !std::isfinite(px) || !std::isfinite(py))
    throw Error("PerspectiveProjection: px and py must be positive (pixels), got px=" + std::to_string(px) +
                " py=" + std::to_string(py));
}

Eigen::Vector2d PerspectiveProjection::project(const Eigen::Vector3d& cX) const {
  const Eigen::Vector2d d = distortion_.apply({px_ * cX.x() / cX.z(), py_ * cX.y() / cX.z()});
  return {u0_ + d.x(), v0_ + d.y()};
}

Eigen::Vector2d PerspectiveProjection::backProject(const Eigen::Vector2d& uv) const {
  Eigen::Vector2d ab;
  distortion_.remove({uv.x() - u0_, uv.y() - v0_}, &ab);
  return {ab.x() / px_, ab.y() / py_};
}

Eigen::Vector2d PerspectiveProjection::project(const Eigen::Vector3d& cX, Eigen::Matrix<double, 2, 3>* dPoint,
                                               Eigen::Matrix<double, 2, 6>* dPose,
                                               Eigen::Matrix<double, 2, 4>* dIntrinsics,
                                               Eigen::Matrix<double, 2, 4>* dDistortion) const {
  const double iz = 1.0 / cX.z();
  const double x = cX.x() * iz, y = cX.y() * iz;
  const Eigen::Vector2d ab(px_ * x, py_ * y);
  const Eigen::Vector2d d = distortion_.apply(ab);
  const Eigen::Matrix2d Jd = distortion_.jacobianOffsets(ab);
  // d(a,b)/d(cX)
  Eigen::Matrix<double, 2, 3> Jab;
  Jab << px_ * iz, 0, -px_ * x * iz, 0, py_ * iz, -py_ * y * iz;
  const Eigen::Matrix<double, 2, 3> Jp = Jd * Jab;
  if (dPoint) *dPoint = Jp;
  if (dPose) *dPose = Jp * pointJacobianLeftPerturbation(cX);
  if (dIntrinsics) {
    *dIntrinsics << Jd(0, 0) * x, Jd(0, 1) * y, 1, 0, Jd(1, 0) * x, Jd(1, 1) * y, 0, 1;
  }
  if (dDistortion) *dDistortion = distortion_.jacobianParameters(ab);
  return {u0_ + d.x(), v0_ + d.y()};
}

vpCameraParameters PerspectiveProjection::toVisp() const {
  if (distortion_.skew != 0 || distortion_.s1 != 0 || distortion_.s2 != 0)
    throw Error("PerspectiveProjection::toVisp: ViSP's camera model has no skew or spiral distortion");
  return vpCameraParameters(px_, py_, u0_, v0_);
}

vpCameraParameters PerspectiveProjection::toVispWithDistortion() const {
  if (distortion_.skew != 0 || distortion_.s1 != 0 || distortion_.s2 != 0)
    throw Error(
        "PerspectiveProjection::toVispWithDistortion: ViSP's camera model has no skew or spiral distortion");
  // k r2 with r2 in pixels equals kud (x^2 + y^2) when px == py; use their mean otherwise.
  const double p = 0.5 * (px_ + py_);
  const double kud = distortion_.k * p * p;
  return vpCameraParameters(px_, py_, u0_, v0_, kud, kud == 0 ? 0.0 : -kud);
}

PerspectiveProjection PerspectiveProjection::fromVisp(const vpCameraParameters& cam) {
  Distortion d;
  if (cam.get_projModel() == vpCameraParameters::perspectiveProjWithDistortion) {
    const double p = 0.5 * (cam.get_px() + cam.get_py());
    d.k = cam.get_kud() / (p * p);
  }
  return PerspectiveProjection(cam.get_px(), cam.get_py(), cam.get_u0(), cam.get_v0(), d);
}

}  // namespace semvs
