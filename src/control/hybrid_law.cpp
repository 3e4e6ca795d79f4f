#include "semvs/control/hybrid_law.hpp"

#include "semvs/core/status.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>

namespace semvs {

HybridLaw::HybridLaw(const vpHomogeneousMatrix& cMf, const LevenbergMarquardtOptions& lm,
                     const std::array<bool, 6>& depth_dofs)
    : cVf_(twistTransform(cMf)), lm_(lm), depth_dofs_(depth_dofs) {}

Matrix6d HybridLaw::pointToOrigin(double Z) {
  Matrix6d T = Matrix6d::Identity();
  // v0 = v_p + p x w = v_p + [p]x w with p = (0, 0, Z): (-Z wy, Z wx, 0).
  T(0, 4) = -Z;
  T(1, 3) = Z;
  return T;
}

Matrix6d HybridLaw::commandToSampleTwist(const Eigen::Vector3d& q) const {
  return cVf_ * stageJacobian(q, Eigen::Matrix3d::Identity(), TwistFrame::kBase);
}

void HybridLaw::compute(const HybridLawInput& in, HybridLawOutput* out) {
  if (!in.photometric || !out)
    throw Error("HybridLaw::compute: needs the photometric equations and an output");
  const FeatureEquations& ph = *in.photometric;
  const Matrix6d T = pointToOrigin(in.axis_depth);
  const Matrix6d Hp = T.transpose() * ph.JtJ * T;
  const Vector6d gp = T.transpose() * ph.Jte;
  // The law returns the camera displacement that cancels e (e + J d = 0); the sample moves by -d.
  Vector6d step = -lm_.step(Hp, gp, ph.squared_error / std::max<long>(1, ph.count), in.photometric_dofs);
  // Depth: Gauss-Newton on its own DoFs (J^T J is diagonal there), undamped: J = e_z makes it -e exactly.
  const bool depth = in.depth && in.depth->count > 0;
  if (depth)
    for (int i = 0; i < 6; ++i)
      if (depth_dofs_[i]) step(i) = in.depth->Jte(i) / in.depth->JtJ(i, i);
  Vector6d u_p = step * in.photometric_lambda;
  for (int i = 0; i < 6; ++i)
    if (depth_dofs_[i]) u_p(i) = depth ? step(i) * in.depth_lambda : 0.0;
  u_p += in.twist_feedforward;
  out->step = step;
  out->sample_twist = T * u_p;
  out->command = commandToSampleTwist(in.pivot_in_base).fullPivLu().solve(out->sample_twist);
}

void HybridLaw::singularValues(const FeatureEquations& eq, const Matrix6d& M, bool with_depth,
                               std::vector<double>* total, std::vector<double>* photometric_only) {
  Vector6d s;
  s << 1e-6, 1e-6, 1e-6, 1e-3, 1e-3, 1e-3;  // per um, per mrad of stage command
  const Matrix6d S = s.asDiagonal();
  const Matrix6d Hs = S * M.transpose() * eq.JtJ * M * S / std::max<long>(1, eq.count);
  // Depth row: f = W - cZ, df = -e_z^T M xi, in um of focus error.
  const Eigen::Matrix<double, 1, 6> r = -M.row(2) * S / 1e-6;
  Matrix6d Ht = Hs;
  if (with_depth) Ht += r.transpose() * r;
  auto sv = [](const Matrix6d& H, std::vector<double>* v) {
    Eigen::SelfAdjointEigenSolver<Matrix6d> es(H);
    v->resize(6);
    for (int i = 5; i >= 0; --i)
      (*v)[static_cast<std::size_t>(5 - i)] = std::sqrt(std::max(0.0, es.eigenvalues()(i)));
  };
  if (total) sv(Ht, total);
  if (photometric_only) sv(Hs, photometric_only);
}

}  // namespace semvs
