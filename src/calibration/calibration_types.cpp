#include "semvs/calibration/calibration_types.hpp"

#include "semvs/core/status.hpp"

#include <cmath>
#include <sstream>

namespace semvs {

const char* toString(DistortionModel model) {
  switch (model) {
    case DistortionModel::kNone:
      return "none";
    case DistortionModel::kRadial:
      return "radial";
    case DistortionModel::kFull:
      return "full";
  }
  return "?";
}

DistortionModel parseDistortionModel(const std::string& text) {
  if (text == "none") return DistortionModel::kNone;
  if (text == "radial") return DistortionModel::kRadial;
  if (text == "full") return DistortionModel::kFull;
  throw Error("unknown distortion model '" + text + "': expected none, radial or full");
}

int CalibrationProblem::usedViewCount() const {
  int n = 0;
  for (const auto& v : views) n += v.used ? 1 : 0;
  return n;
}

void CalibrationProblem::validate(int min_views) const {
  if (width == 0 || height == 0) throw Error("calibration: the image size is not set");
  if (object_points.size() < 4)
    throw Error("calibration: the pattern has " + std::to_string(object_points.size()) +
                " points, at least 4 are needed");
  for (const auto& p : object_points)
    if (!p.allFinite() || p.z() != 0) throw Error("calibration: object points must be finite and on z = 0");
  for (const auto& v : views) {
    if (!v.used) continue;
    if (v.points.size() != object_points.size())
      throw Error("calibration: view '" + v.name + "' has " + std::to_string(v.points.size()) +
                  " points for " + std::to_string(object_points.size()) + " pattern points");
    for (const auto& p : v.points)
      if (!p.allFinite()) throw Error("calibration: view '" + v.name + "' has a non-finite image point");
  }
  const int used = usedViewCount();
  if (used < min_views) {
    std::ostringstream msg;
    msg << "calibration needs at least " << min_views << " usable views, got " << used << " of "
        << views.size();
    int listed = 0;
    for (const auto& v : views) {
      if (v.used || listed >= 4) continue;
      msg << (listed == 0 ? " (" : "; ") << v.name << ": " << v.reason;
      ++listed;
    }
    if (listed > 0) msg << (listed < static_cast<int>(views.size()) - used ? "; ...)" : ")");
    throw Error(msg.str());
  }
}

}  // namespace semvs
