// The control building blocks: the eye-to-hand twist chain against finite differences of the platform pose,
// the LM step (masking, damping schedule), the depth laws' signs, and the options' checks.
#include "semvs/control/depth_law.hpp"
#include "semvs/control/eye_to_hand.hpp"
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/control/levenberg_marquardt_law.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/features/defocus.hpp"
#include "test_support.hpp"

#include <visp3/core/vpExponentialMap.h>

#include <gtest/gtest.h>

namespace semvs {
namespace {

// Twist (v, w) at c's origin, in c, of the motion cMs(0) -> cMs(h): log(cMs(h) cMs(0)^-1) / h.
Vector6d spatialTwist(const vpHomogeneousMatrix& A, const vpHomogeneousMatrix& B, double h) {
  const vpColVector v = vpExponentialMap::inverse(B * A.inverse(), 1.0);
  Vector6d out;
  for (int i = 0; i < 6; ++i) out(i) = v[i] / h;
  return out;
}

TEST(EyeToHand, StageCommandToSemTwistMatchesThePlatformMotion) {
  // cMf of docs/frames.md, a pose away from zero and a pivot away from the origin: moving the pivot with
  // xi for h must move the sample as u = cV_F FJ(q) xi.
  vpHomogeneousMatrix cMf;
  cMf[1][1] = -1, cMf[2][2] = -1, cMf[2][3] = 5e-3;
  const StagePose pose{12e-6, -7e-6, 20e-6, 4, -2, 9};
  const Eigen::Vector3d c(3e-6, -2e-6, 1e-6);
  Vector6d xi;
  xi << 2e-6, -1e-6, 3e-6, 0.01, -0.02, 0.03;
  const double h = 1e-4;
  // The relative pivot (platform point c) moves with v; the platform turns with w about it (in F).
  const vpHomogeneousMatrix FMp = platformFromPose(pose, c);
  const Eigen::Vector3d q = pivotInBase(pose, c, PivotMode::kRelative);
  const Eigen::Vector4d qh = toEigen(FMp) * Eigen::Vector4d(c.x(), c.y(), c.z(), 1);
  EXPECT_LT((qh.head<3>() - q).norm(), 1e-15);
  vpColVector w6(6, 0.0);
  for (int i = 0; i < 3; ++i) w6[i + 3] = xi(i + 3) * h;
  const Eigen::Matrix4d Rw = toEigen(vpExponentialMap::direct(w6, 1.0));
  Eigen::Matrix4d next = Eigen::Matrix4d::Identity();
  next.topLeftCorner<3, 3>() = Rw.topLeftCorner<3, 3>() * toEigen(FMp).topLeftCorner<3, 3>();
  next.topRightCorner<3, 1>() = q + xi.head<3>() * h - next.topLeftCorner<3, 3>() * c;
  const Vector6d u_num = spatialTwist(cMf * FMp, cMf * toVisp(next), h);
  const Vector6d u = semTwistFromStageCommand(cMf, q) * xi;
  EXPECT_LT(test::relativeError(u, u_num), 1e-4);
}

TEST(EyeToHand, PoseChartRoundTripAndDisplacement) {
  const StagePose pose{12e-6, -7e-6, 20e-6, 4, -2, 9};
  const Eigen::Vector3d c(3e-6, -2e-6, 1e-6);
  const StagePose back = poseFromPlatform(platformFromPose(pose, c), c);
  EXPECT_NEAR(back.x, pose.x, 1e-15);
  EXPECT_NEAR(back.z, pose.z, 1e-15);
  EXPECT_NEAR(back.rz_deg, pose.rz_deg, 1e-12);
  EXPECT_NEAR(back.rx_deg, pose.rx_deg, 1e-12);
  // A displacement D in the SEM frame applied through the chart gives cMs' = D cMs.
  vpHomogeneousMatrix cMf;
  cMf[1][1] = -1, cMf[2][2] = -1, cMf[2][3] = 5e-3;
  vpHomogeneousMatrix D;
  D.buildFrom(1e-6, -2e-6, 3e-6, 0, 0, vpMath::rad(5));
  const StagePose moved = displacePlatformInSem(pose, c, cMf, D);
  const Eigen::Matrix4d lhs = toEigen(cMf * platformFromPose(moved, c));
  const Eigen::Matrix4d rhs = toEigen(D * cMf * platformFromPose(pose, c));
  EXPECT_LT((lhs - rhs).norm(), 1e-12);
}

TEST(EyeToHand, TwistTransformIsViSPs) {
  const vpHomogeneousMatrix M(1e-3, 2e-3, 5e-3, 0.1, -0.2, 0.3);
  const vpVelocityTwistMatrix V(M);
  const Matrix6d E = twistTransform(M);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) EXPECT_NEAR(E(i, j), V[i][j], 1e-15);
}

TEST(LevenbergMarquardt, StepSolvesTheMaskedNormalEquations) {
  Eigen::Matrix<double, 40, 6> J = Eigen::Matrix<double, 40, 6>::Random();
  J.col(3) *= 1e4;  // badly scaled columns, as metres against radians
  const Eigen::Matrix<double, 40, 1> e = Eigen::Matrix<double, 40, 1>::Random();
  const Matrix6d H = J.transpose() * J;
  const Vector6d g = J.transpose() * e;
  LevenbergMarquardtOptions o;
  o.mu_initial = 0;
  LevenbergMarquardtLaw law(o);
  const std::array<bool, 6> all{true, true, true, true, true, true};
  const Vector6d d = law.dampedStep(H, g, 0, all);
  EXPECT_LT(test::relativeError(d, -H.ldlt().solve(g)), 1e-9);
  // Masked: the free DoFs solve their sub-system, the others stay 0.
  const std::array<bool, 6> mask{true, false, true, false, true, true};
  const Vector6d m = law.dampedStep(H, g, 0, mask);
  EXPECT_EQ(m(1), 0);
  EXPECT_EQ(m(3), 0);
  Eigen::Matrix4d Hs;
  Eigen::Vector4d gs;
  const int idx[4] = {0, 2, 4, 5};
  for (int r = 0; r < 4; ++r) {
    gs(r) = g(idx[r]);
    for (int c = 0; c < 4; ++c) Hs(r, c) = H(idx[r], idx[c]);
  }
  const Eigen::Vector4d xs = -Hs.ldlt().solve(gs);
  for (int r = 0; r < 4; ++r) EXPECT_NEAR(m(idx[r]), xs(r), 1e-9 * xs.norm());
  // Damping shortens the step.
  EXPECT_LT(law.dampedStep(H, g, 1.0, all).norm(), d.norm());
  // A singular system gives no step rather than garbage.
  // No information at all: the step cannot be solved for, and says so (NaN) instead of a zero step that
  // would read as convergence.
  EXPECT_FALSE(law.dampedStep(Matrix6d::Zero(), g, 0, all).allFinite());
}

TEST(LevenbergMarquardt, MuSchedule) {
  LevenbergMarquardtOptions o;
  LevenbergMarquardtLaw law(o);
  const Matrix6d H = Matrix6d::Identity();
  const Vector6d g = Vector6d::Ones();
  const std::array<bool, 6> all{true, true, true, true, true, true};
  law.step(H, g, 100, all);
  EXPECT_DOUBLE_EQ(law.mu(), o.mu_initial);  // first call: only records the cost
  law.step(H, g, 90, all);
  EXPECT_DOUBLE_EQ(law.mu(), o.mu_initial * o.mu_decrease);
  law.step(H, g, 90.5, all);  // within the noise tolerance: unchanged
  EXPECT_DOUBLE_EQ(law.mu(), o.mu_initial * o.mu_decrease);
  law.step(H, g, 120, all);
  EXPECT_DOUBLE_EQ(law.mu(), o.mu_initial * o.mu_decrease * o.mu_increase);
  law.reset();
  EXPECT_DOUBLE_EQ(law.mu(), o.mu_initial);
  o.mu_decrease = 2;
  EXPECT_THROW(o.validate(), Error);
}

TEST(DepthLaw, SignsFollowTheFocusError) {
  // f = W - cZ. Sample nearer than desired (f > f*): cZ must grow.
  EXPECT_GT(focusDepthRate(5e-6, 0, 1.0), 0);
  EXPECT_LT(focusDepthRate(-5e-6, 0, 1.0), 0);
  EXPECT_DOUBLE_EQ(focusDepthRate(3e-6, 3e-6, 1.0), 0);
  // The G law: desired in focus (G* the peak), current at f = +10 um on the beam model: G < G*,
  // dG/dsigma < 0, dsigma/df > 0 -> cZ grows (towards focus). At f = -10 um the sign flips.
  const BeamModel b = beamModelFromSettings(SemSettings());
  for (double f : {10e-6, -10e-6}) {
    SharpnessDepthInput in;
    in.G = 80, in.G_star = 100, in.dG_dsigma = -50, in.dsigma_df = b.dSigmaDf(f);
    const double rate = sharpnessDepthRate(in, 1.0);
    EXPECT_GT(rate * f, 0) << f;
  }
  // Near focus L_G vanishes: the law refuses rather than dividing by ~0.
  SharpnessDepthInput at_focus;
  at_focus.G = 99, at_focus.G_star = 100, at_focus.dG_dsigma = -50, at_focus.dsigma_df = b.dSigmaDf(0);
  EXPECT_EQ(sharpnessDepthRate(at_focus, 1.0, 1e-3), 0.0);
}

TEST(HybridServoOptions, Validate) {
  HybridServoOptions o;
  EXPECT_NO_THROW(o.validate());
  EXPECT_EQ(o.pyramid.size(), 3u);
  EXPECT_EQ(o.pyramid.back().level, 0);
  o.photometric_gain = 0;
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.pyramid.clear();
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.wobble = -1;
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.pyramid[1].level = 9;
  EXPECT_THROW(o.validate(), Error);
}

}  // namespace
}  // namespace semvs
