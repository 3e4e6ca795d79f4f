// The hybrid law alone, on synthetic normal equations: the closed-form LM step, the sample-point transform,
// the depth feature's DoF, and the mapping of the sample twist to the stage command through cV_F and FJ
// against ViSP's vpVelocityTwistMatrix.
#include "semvs/control/hybrid_law.hpp"
#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <visp3/core/vpVelocityTwistMatrix.h>

#include <gtest/gtest.h>

#include <cmath>

namespace semvs {
namespace {

// The SEM frame of docs/frames.md: c looks down at F, 5 mm above it, rotated a little.
vpHomogeneousMatrix semFromBase() {
  return vpHomogeneousMatrix(0.2e-3, -0.1e-3, 5e-3, M_PI - 0.02, 0.03, 0.4);
}

FeatureEquations diagonalEquations(const Vector6d& h, const Vector6d& g) {
  FeatureEquations eq;
  eq.JtJ = h.asDiagonal();
  eq.Jte = g;
  eq.squared_error = 100;
  eq.count = 10;
  return eq;
}

TEST(HybridLaw, DiagonalNormalEquationsGiveTheClosedFormLevenbergMarquardtStep) {
  LevenbergMarquardtOptions lm;
  lm.mu_initial = 0.25;
  HybridLaw law(semFromBase(), lm);
  Vector6d h, g;
  h << 4e12, 9e12, 1e12, 2e4, 3e4, 5e3;
  g << 2e6, -3e6, 7e5, 10, -4, 2;
  const FeatureEquations eq = diagonalEquations(h, g);
  HybridLawInput in;
  in.photometric = &eq;
  in.photometric_dofs = {true, true, false, true, true, true};
  in.photometric_lambda = 2.5;
  in.axis_depth = 0;  // the sample point at c's origin: T = I
  HybridLawOutput out;
  law.compute(in, &out);
  // The first call after construction damps with mu_initial: (H + mu diag H) d = -g, d_i = -g_i / (h_i (1
  // + mu)); the sample moves by -d.
  for (int i : {0, 1, 3, 4, 5}) {
    const double expected = g(i) / (h(i) * (1 + 0.25));
    EXPECT_NEAR(out.step(i), expected, 1e-12 * std::abs(expected)) << i;
    EXPECT_NEAR(out.sample_twist(i), 2.5 * expected, 1e-12 * std::abs(expected)) << i;
  }
  EXPECT_EQ(out.step(2), 0);  // vz is not a photometric DoF here
  EXPECT_EQ(out.sample_twist(2), 0);
  EXPECT_EQ(law.mu(), 0.25);
}

TEST(HybridLaw, TwistFeedforwardAddsToTheStepsTwistAtTheSamplePoint) {
  HybridLaw law(semFromBase());
  Vector6d h, g;
  h << 4e12, 9e12, 1e12, 2e4, 3e4, 5e3;
  g << 2e6, -3e6, 7e5, 10, -4, 2;
  const FeatureEquations eq = diagonalEquations(h, g);
  HybridLawInput in;
  in.photometric = &eq;
  in.photometric_lambda = 2.5;
  in.axis_depth = 5e-3;
  HybridLawOutput without, with;
  law.compute(in, &without);
  law.reset();
  in.twist_feedforward << 0.3e-9, -0.2e-9, 0, 0, 0, 0;
  law.compute(in, &with);
  // The step is the features' alone; the twist at c's origin gains T(p) times the feed-forward, and the
  // command the stage twist that makes it.
  EXPECT_EQ(with.step, without.step);
  const Vector6d expected = without.sample_twist + HybridLaw::pointToOrigin(5e-3) * in.twist_feedforward;
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(with.sample_twist(i), expected(i), 1e-18) << i;
  const Matrix6d M = law.commandToSampleTwist(in.pivot_in_base);
  const Vector6d back = M * with.command;
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(back(i), expected(i), 1e-15) << i;
}

TEST(HybridLaw, StepAtTheSamplePointIsTheTransformedSystemsAndItsTwistIsCarriedToTheOrigin) {
  LevenbergMarquardtOptions lm;
  lm.mu_initial = 0.1;
  HybridLaw law(semFromBase(), lm);
  Eigen::Matrix<double, 30, 6> J = Eigen::Matrix<double, 30, 6>::Random();
  const Eigen::Matrix<double, 30, 1> e = Eigen::Matrix<double, 30, 1>::Random();
  FeatureEquations eq;
  eq.JtJ = J.transpose() * J;
  eq.Jte = J.transpose() * e;
  eq.squared_error = e.squaredNorm();
  eq.count = 30;
  HybridLawInput in;
  in.photometric = &eq;
  in.photometric_dofs = {true, true, true, true, true, true};
  in.photometric_lambda = 1;
  in.axis_depth = 0.8;
  HybridLawOutput out;
  law.compute(in, &out);
  // At p the interaction is J T (T = [I [p]x; 0 I]): the LM step of (T^T H T, T^T g) in closed form.
  Matrix6d T = Matrix6d::Identity();
  T(0, 4) = -0.8, T(1, 3) = 0.8;
  const Matrix6d Hp = T.transpose() * eq.JtJ * T;
  const Vector6d gp = T.transpose() * eq.Jte;
  const Matrix6d A = Hp + 0.1 * Matrix6d(Hp.diagonal().asDiagonal());
  const Vector6d expected = A.inverse() * gp;
  EXPECT_LT(test::relativeError(out.step, expected), 1e-9);
  // vz belongs to the depth feature: without it, it is not driven, whatever the photometric step says.
  Vector6d u_p = expected;
  u_p(2) = 0;
  EXPECT_LT(test::relativeError(out.sample_twist, T * u_p), 1e-9);
  // A twist at p moves c's origin by p x w on top of v.
  EXPECT_NEAR(out.sample_twist(0), expected(0) - 0.8 * expected(4), 1e-12);
  EXPECT_NEAR(out.sample_twist(1), expected(1) + 0.8 * expected(3), 1e-12);
  EXPECT_EQ(out.sample_twist(2), 0);
}

TEST(HybridLaw, DepthFeatureDrivesVzWithItsOwnGainAndUndamped) {
  HybridLaw law(semFromBase());
  Vector6d h, g;
  h << 1, 1, 1, 1, 1, 1;
  g << 1, 2, 3, 4, 5, 6;
  const FeatureEquations photometric = diagonalEquations(h, g);
  FeatureEquations depth;
  depth.JtJ(2, 2) = 1;  // J = e_z
  depth.Jte(2) = 3e-6;  // e = 3 um
  depth.count = 1;
  HybridLawInput in;
  in.photometric = &photometric;
  in.photometric_dofs = {true, true, true, true, true, true};  // even if the photometric law had vz
  in.photometric_lambda = 2;
  in.depth = &depth;
  in.depth_lambda = 0.5;
  HybridLawOutput out;
  law.compute(in, &out);
  EXPECT_EQ(out.step(2), 3e-6);  // -d, d = -(J^T J)^-1 J^T e: the whole error, no damping
  EXPECT_EQ(out.sample_twist(2), 0.5 * 3e-6);
  // Without the depth feature, vz is not driven at all.
  in.depth = nullptr;
  law.compute(in, &out);
  EXPECT_EQ(out.sample_twist(2), 0);
}

TEST(HybridLaw, CommandMapsToTheSampleTwistThroughViSPsVelocityTwistMatrixAndTheStageJacobian) {
  const vpHomogeneousMatrix cMf = semFromBase();
  HybridLaw law(cMf);
  const Eigen::Vector3d q(1e-3, -2e-3, 4e-3);
  // ViSP: cV_F of cMf, times FJ = [I [q]x; 0 I] (the pivot point's velocity -> F's origin's).
  const vpVelocityTwistMatrix cVf(cMf);
  vpMatrix FJ;
  FJ.eye(6);
  const vpMatrix qx = vpColVector::skew(vpColVector(std::vector<double>{q.x(), q.y(), q.z()}));
  FJ.insert(qx, 0, 3);
  const vpMatrix M = static_cast<vpMatrix>(cVf) * FJ;
  const Matrix6d E = law.commandToSampleTwist(q);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) EXPECT_NEAR(E(i, j), M[i][j], 1e-15) << i << "," << j;

  Vector6d h, g;
  h << 3, 2, 1, 5, 4, 6;
  g << 1e-1, -2e-1, 0, 3e-2, 1e-2, -5e-2;
  const FeatureEquations eq = diagonalEquations(h, g);
  HybridLawInput in;
  in.photometric = &eq;
  in.photometric_lambda = 1;
  in.pivot_in_base = q;
  HybridLawOutput out;
  law.compute(in, &out);
  // The command, sent to the stage, moves the sample with the law's twist: M xi = u.
  vpColVector xi(6);
  for (int i = 0; i < 6; ++i) xi[i] = out.command(i);
  const vpColVector u = M * xi;
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(u[i], out.sample_twist(i), 1e-12) << i;
}

TEST(HybridLaw, SingularValuesOfTheComposedJacobian) {
  // With M = I and J^T J / N = diag(s^2) (per m and rad), the scaled singular values are s per um / mrad.
  FeatureEquations eq;
  Vector6d s;
  s << 118e6, 117e6, 0, 0.2e3, 0.25e3, 4.8e3;  // grey levels per m and per rad
  eq.JtJ = Matrix6d(s.cwiseProduct(s).asDiagonal()) * 4;
  eq.count = 4;
  std::vector<double> total, photometric;
  HybridLaw::singularValues(eq, Matrix6d::Identity(), true, &total, &photometric);
  ASSERT_EQ(total.size(), 6u);
  ASSERT_EQ(photometric.size(), 6u);
  const std::vector<double> expected_photometric{118, 117, 4.8, 0.25, 0.2, 0};
  const std::vector<double> expected_total{118, 117, 4.8, 1.0, 0.25, 0.2};  // the depth row: 1 um per um
  for (int i = 0; i < 6; ++i) {
    EXPECT_NEAR(photometric[i], expected_photometric[i], 1e-9 * 118) << i;
    EXPECT_NEAR(total[i], expected_total[i], 1e-9 * 118) << i;
  }
}

}  // namespace
}  // namespace semvs
