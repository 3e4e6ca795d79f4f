#include "semvs/devices/microscope.hpp"

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {
Status outOfRange(const char* what, const char* unit, double value, double lo, double hi) {
  char buf[200];
  std::snprintf(buf, sizeof buf, "%s = %.6g%s is outside [%.6g, %.6g]%s", what, value, unit, lo, hi, unit);
  return Status(StatusCode::kInvalidArgument, buf);
}
}  // namespace

Status Microscope::checkWorkingDistance(const MicroscopeLimits& l, double wd) {
  if (!std::isfinite(wd) || wd < l.working_distance_min || wd > l.working_distance_max)
    return outOfRange("working distance", " m", wd, l.working_distance_min, l.working_distance_max);
  return Status::ok();
}

Status Microscope::checkMagnification(const MicroscopeLimits& l, double m) {
  if (!std::isfinite(m) || m < l.magnification_min || m > l.magnification_max)
    return outOfRange("magnification", "", m, l.magnification_min, l.magnification_max);
  return Status::ok();
}

Status Microscope::checkScanSpeed(const MicroscopeLimits& l, int s) {
  if (s < l.scan_speed_min || s > l.scan_speed_max)
    return outOfRange("scan speed", "", s, l.scan_speed_min, l.scan_speed_max);
  return Status::ok();
}

Status MicroscopeBase::setMagnification(double m) {
  if (m == magnification()) return Status::ok();
  return Status(StatusCode::kNotSupported, "this microscope cannot change its magnification");
}

Status MicroscopeBase::setScanSpeed(int s) {
  if (s == scanSpeed()) return Status::ok();
  return Status(StatusCode::kNotSupported, "this microscope cannot change its scan speed");
}

}  // namespace semvs
