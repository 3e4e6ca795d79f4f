#include "semvs/camera/camera_model.hpp"

#include "semvs/core/status.hpp"

#include <cmath>
#include <sstream>

namespace semvs {

const char* toString(CameraModelKind kind) {
  return kind == CameraModelKind::kParallel ? "parallel" : "perspective";
}

CameraModelKind parseCameraModelKind(const std::string& text) {
  if (text == "parallel") return CameraModelKind::kParallel;
  if (text == "perspective") return CameraModelKind::kPerspective;
  throw Error("unknown camera model '" + text + "': expected parallel or perspective");
}

namespace {

std::string number(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

void requireFinite(const char* field, double v) {
  if (!std::isfinite(v))
    throw Error(std::string("camera model: ") + field + " is not finite (" + number(v) + ")");
}

}  // namespace

void CameraModel::validate() const {
  for (const auto& [name, v] : {std::pair<const char*, double>{"px", px}, {"py", py}}) {
    if (!std::isfinite(v) || !(v > 0))
      throw Error(std::string("camera model: ") + name + " must be a positive finite number, got " +
                  number(v));
  }
  requireFinite("u0", u0);
  requireFinite("v0", v0);
  for (int i = 0; i < Distortion::kNumParameters; ++i) {
    const std::string field = std::string("distortion.") + Distortion::parameterName(i);
    requireFinite(field.c_str(), distortion.toVector()[i]);
  }
  if (width == 0) throw Error("camera model: width must be at least 1 pixel");
  if (height == 0) throw Error("camera model: height must be at least 1 pixel");
}

ParallelProjection CameraModel::parallel() const {
  if (kind != CameraModelKind::kParallel) throw Error("camera model: perspective, not parallel");
  return ParallelProjection(px, py, u0, v0, distortion);
}

PerspectiveProjection CameraModel::perspective() const {
  if (kind != CameraModelKind::kPerspective) throw Error("camera model: parallel, not perspective");
  return PerspectiveProjection(px, py, u0, v0, distortion);
}

Eigen::Vector2d CameraModel::project(const Eigen::Vector3d& cX) const {
  return kind == CameraModelKind::kParallel ? parallel().project(cX) : perspective().project(cX);
}

Eigen::Vector2d CameraModel::project(const Eigen::Vector3d& cX, Eigen::Matrix<double, 2, 3>* dPoint,
                                     Eigen::Matrix<double, 2, 6>* dPose,
                                     Eigen::Matrix<double, 2, 4>* dIntrinsics,
                                     Eigen::Matrix<double, 2, 4>* dDistortion) const {
  return kind == CameraModelKind::kParallel
             ? parallel().project(cX, dPoint, dPose, dIntrinsics, dDistortion)
             : perspective().project(cX, dPoint, dPose, dIntrinsics, dDistortion);
}

Eigen::Vector2d CameraModel::backProject(const Eigen::Vector2d& uv) const {
  return kind == CameraModelKind::kParallel ? parallel().backProject(uv) : perspective().backProject(uv);
}

CameraModel CameraModel::atLevel(int level) const {
  if (level < 0 || level > 30)
    throw Error("camera model: pyramid level " + std::to_string(level) + " outside [0, 30]");
  CameraModel m = *this;
  const double s = std::ldexp(1.0, -level);
  m.px = px * s;
  m.py = py * s;
  m.u0 = u0 * s;
  m.v0 = v0 * s;
  // Offsets from the principal point scale by s: k a r2 keeps its pixels if k grows by 1/s^2, s r2 by 1/s.
  m.distortion.k = distortion.k / (s * s);
  m.distortion.s1 = distortion.s1 / s;
  m.distortion.s2 = distortion.s2 / s;
  for (int l = 0; l < level; ++l) {
    m.width = (m.width + 1) / 2;
    m.height = (m.height + 1) / 2;
  }
  return m;
}

std::string CameraModel::toString() const {
  const char* unit = kind == CameraModelKind::kParallel ? " px/m" : " px";
  std::ostringstream s;
  s.precision(10);
  s << semvs::toString(kind) << ' ' << width << 'x' << height << " px " << px << unit << " py " << py << unit
    << " u0 " << u0 << " v0 " << v0 << " distortion k " << distortion.k << " skew " << distortion.skew
    << " s1 " << distortion.s1 << " s2 " << distortion.s2;
  return s.str();
}

}  // namespace semvs
