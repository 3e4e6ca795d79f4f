#pragma once
// The static autofocus methods behind one signature, with the DOF the test knows, for the tests that run
// each of them from the same starts (static_autofocus_test on the fake SEM, the regression on the simulator).

#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/autofocus/golden_autofocus.hpp"
#include "semvs/autofocus/servo_autofocus.hpp"
#include "semvs/autofocus/sweep_autofocus.hpp"

#include <functional>

namespace semvs::test {

using Method = std::function<AutofocusResult(Microscope&, double dof)>;

inline AutofocusResult fit(Microscope& m, double dof) {
  FitOptions o;
  o.scale.depth_of_field = dof;
  return fitAutofocus(m, o);
}
inline AutofocusResult servo(Microscope& m, double dof) {
  ServoOptions o;
  o.scale.depth_of_field = dof;
  return servoAutofocus(m, o);
}
inline AutofocusResult golden(Microscope& m, double dof) {
  GoldenOptions o;
  o.scale.depth_of_field = dof;
  return goldenAutofocus(m, o);
}
inline AutofocusResult sweep(Microscope& m, double) {
  return sweepAutofocus(m);
}

}  // namespace semvs::test
