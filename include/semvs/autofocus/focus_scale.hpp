#pragma once
// The length scale every autofocus step is measured in: the depth of field DOF = 2 delta WD / (A M)
// (docs/physics.md). With the pixel size on the sample p = delta / M this is 2 p WD / A, which a Microscope can
// tell apart from the aperture A, so methods take the DOF given or estimate it from the device.

#include "semvs/devices/microscope.hpp"

namespace semvs {

struct FocusScale {
  double depth_of_field = 0;  // metres; 0: estimated from the microscope with `aperture`
  double aperture = 30e-6;    // metres, the objective aperture A (Auriga default), used only when estimating

  void validate() const;  // throws semvs::Error naming the bad field
  // The DOF in metres: depth_of_field if given, else 2 p WD / A at the microscope's current settings.
  double resolve(const Microscope& microscope) const;
};

}  // namespace semvs
