#pragma once
// The hybrid servo's control law, apart from any device: it composes the features' normal equations into
// the sample twist and maps that to the stage command (docs/servo.md).
//
//   photometric (J^T J, J^T e) -> Levenberg-Marquardt step on the rung's DoFs, at the sample point p on
//     the optical axis (a rotation about the sample does not move its centre: the rotation and translation
//     columns stay apart, about c's origin they differ only by the 5 mm lever arm);
//   depth (J^T J, J^T e)       -> Gauss-Newton step on its DoFs (vz), which the photometric law never drives;
//   step * lambda per feature  -> sample twist u_p at p -> u = T(p) u_p at c's origin, in c
//   -> stage command xi = (cV_F FJ(q))^-1 u  (Stage::setVelocity with TwistFrame::kBase).
// The features give J for the camera displacement d that cancels e (e + J d = 0); the sample moves by -d,
// so the reported step (the estimated remaining sample displacement) is -d. cV_F is computed once from
// cMf, FJ(q) at each call: compute() does not allocate.

#include "semvs/control/eye_to_hand.hpp"
#include "semvs/control/levenberg_marquardt_law.hpp"
#include "semvs/features/photometric.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <array>
#include <vector>

namespace semvs {

struct HybridLawInput {
  const FeatureEquations* photometric = nullptr;  // required
  std::array<bool, 6> photometric_dofs{true, true, false, true, true, true};
  double photometric_lambda = 0;            // 1/s: the fraction of the step commanded per second
  const FeatureEquations* depth = nullptr;  // null: the depth DoFs are not driven (their twist is 0)
  double depth_lambda = 0;                  // 1/s
  double axis_depth = 0;                    // metres: Z of the sample point p on the optical axis
  Eigen::Vector3d pivot_in_base = Eigen::Vector3d::Zero();  // q (devices/stage.hpp pivotInBase)
  // A sample twist at p (in c, m/s and rad/s) added to the steps' before the mapping to the stage: the
  // feed-forward of a motion of the view the loop follows (HybridServo: the SEM's slow image drift).
  Vector6d twist_feedforward = Vector6d::Zero();
};

struct HybridLawOutput {
  Vector6d step = Vector6d::Zero();          // estimated remaining sample displacement at p, in c
  Vector6d sample_twist = Vector6d::Zero();  // u, at c's origin in c
  Vector6d command = Vector6d::Zero();       // xi, the stage twist about the pivot in F
};

class HybridLaw {
 public:
  // cMf: the stage base in the SEM frame. depth_dofs: the DoFs the depth feature drives (vz).
  HybridLaw(const vpHomogeneousMatrix& cMf, const LevenbergMarquardtOptions& lm = {},
            const std::array<bool, 6>& depth_dofs = {false, false, true, false, false, false});

  void compute(const HybridLawInput& in, HybridLawOutput* out);
  void reset() { lm_.reset(); }  // LM damping back to its start (a new rung, a new run)
  double mu() const { return lm_.mu(); }

  const Matrix6d& cVf() const { return cVf_; }
  // M = cV_F FJ(q): stage command -> sample twist at c's origin in c (so J = -L M).
  Matrix6d commandToSampleTwist(const Eigen::Vector3d& pivot_in_base) const;
  // Twist at the point (0, 0, Z) of c -> the same motion at c's origin: T = [I, [p]x; 0, I].
  static Matrix6d pointToOrigin(double Z);

  // Singular values (largest first) of the Jacobian J = -L M with photometric rows scaled by 1/sqrt(N),
  // columns per um and per mrad of stage command: *photometric of the photometric block alone, *total with
  // the depth row (um of focus error per um) if with_depth. The vectors are resized to 6 (no allocation
  // once they have been).
  static void singularValues(const FeatureEquations& photometric, const Matrix6d& M, bool with_depth,
                             std::vector<double>* total, std::vector<double>* photometric_only);

 private:
  Matrix6d cVf_;
  LevenbergMarquardtLaw lm_;
  std::array<bool, 6> depth_dofs_;
};

}  // namespace semvs
