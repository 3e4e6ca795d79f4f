#include "semvs/calibration/calibrator.hpp"

#include "semvs/core/status.hpp"

#include <cmath>
#include <limits>
#include <string>

// CalibrationResult's accessors, apart from the calibrator's solver: the calibration file's reader and writer
// use them, and the fuzz targets link that reader without the solver.
namespace semvs {

ParallelProjection CalibrationResult::parallel() const {
  if (model != CameraModelKind::kParallel)
    throw Error("CalibrationResult: the model is perspective, not parallel");
  return ParallelProjection(px, py, u0, v0, distortion);
}

PerspectiveProjection CalibrationResult::perspective() const {
  if (model != CameraModelKind::kPerspective)
    throw Error("CalibrationResult: the model is parallel, not perspective");
  return PerspectiveProjection(px, py, u0, v0, distortion);
}

const ParameterEstimate* CalibrationResult::find(const std::string& name) const {
  for (const auto& p : intrinsics)
    if (p.name == name) return &p;
  for (const auto& p : distortion_terms)
    if (p.name == name) return &p;
  return nullptr;
}

double CalibrationResult::relativeStd(const std::string& name) const {
  const ParameterEstimate* p = find(name);
  if (!p || p->value == 0) return std::numeric_limits<double>::infinity();
  return p->std / std::abs(p->value);
}

double CalibrationResult::sumSquaredResiduals() const {
  double s = 0;
  for (const auto& v : views)
    for (const auto& r : v.residuals) s += r.squaredNorm();
  return s;
}

}  // namespace semvs
