#include "semvs/autofocus/focus_scale.hpp"

#include <cmath>

namespace semvs {

void FocusScale::validate() const {
  if (!(depth_of_field >= 0) || !std::isfinite(depth_of_field))
    throw Error("FocusScale.depth_of_field must be >= 0 (metres; 0 estimates it)");
  if (!(aperture > 0) || !std::isfinite(aperture)) throw Error("FocusScale.aperture must be > 0 (metres)");
}

double FocusScale::resolve(const Microscope& microscope) const {
  validate();
  if (depth_of_field > 0) return depth_of_field;
  // DOF = 2 delta WD / (A M) = 2 p WD / A with p = delta / M the pixel size on the sample.
  const double dof = 2 * microscope.pixelSizeX() * microscope.workingDistance() / aperture;
  if (!(dof > 0) || !std::isfinite(dof))
    throw Error("FocusScale: cannot estimate the depth of field from the microscope (pixel size or WD is 0)");
  return dof;
}

}  // namespace semvs
