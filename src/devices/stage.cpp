#include "semvs/devices/stage.hpp"

#include <cmath>
#include <cstdio>

namespace semvs {

bool StageLimits::contains(const StagePose& p) const {
  return check(p).isOk();
}

Status StageLimits::check(const StagePose& p) const {
  const auto a = p.toArray(), lo = min.toArray(), hi = max.toArray();
  static const char* names[] = {"x", "y", "z", "rx", "ry", "rz"};
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(a[i]) || a[i] < lo[i] || a[i] > hi[i]) {
      const char* unit = i < 3 ? " m" : " deg";
      char buf[200];
      std::snprintf(buf, sizeof buf, "%s = %.6g%s is outside [%.6g, %.6g]%s", names[i], a[i], unit, lo[i],
                    hi[i], unit);
      return Status(StatusCode::kPoseUnreachable, buf);
    }
  }
  return Status::ok();
}

}  // namespace semvs
