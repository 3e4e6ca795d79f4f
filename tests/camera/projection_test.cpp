// The camera models against their definitions and their analytic Jacobians against central differences.
#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"
#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <Eigen/Geometry>

#include <gtest/gtest.h>

#include <random>

namespace semvs {
namespace {

// Distortion at ten times the magnitudes Cui & Marchand measured so every term matters numerically.
const Distortion kStrong{-5e-9, 0.03, 8e-6, -6e-6};

// (U, U, z0 + U), drawn z, y, x, one per statement: the order GCC gave the arguments when these tests were
// written (a call's arguments are unsequenced; Clang goes left to right).
template <class Distribution>
Eigen::Vector3d drawnPoint(Distribution& U, std::mt19937& rng, double z0) {
  const double z = z0 + U(rng), y = U(rng), x = U(rng);
  return {x, y, z};
}

template <class Model>
void checkJacobians(const Model& cam, const Eigen::Vector3d& cX, double tol) {
  Eigen::Matrix<double, 2, 3> dPoint;
  Eigen::Matrix<double, 2, 6> dPose;
  Eigen::Matrix<double, 2, 4> dIntr, dDist;
  const Eigen::Vector2d uv = cam.project(cX, &dPoint, &dPose, &dIntr, &dDist);
  EXPECT_LT((uv - cam.project(cX)).norm(), 1e-12);

  const double s = cX.norm();
  auto fPoint = [&](const Eigen::VectorXd& X) -> Eigen::VectorXd { return cam.project(Eigen::Vector3d(X)); };
  EXPECT_LT(
      test::relativeError(dPoint, test::numericJacobian(fPoint, cX, Eigen::Vector3d::Constant(s * 1e-5))),
      tol);

  auto fPose = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
    const Eigen::Vector3d w = d.tail<3>();
    const double angle = w.norm();
    const Eigen::Matrix3d R =
        angle > 0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
    // exp of a left twist: for the point only R X + t matters to first order; use exact rotation.
    return cam.project(R * cX + d.head<3>());
  };
  Eigen::VectorXd h(6);
  h << s * 1e-5, s * 1e-5, s * 1e-5, 1e-5, 1e-5, 1e-5;
  EXPECT_LT(test::relativeError(dPose, test::numericJacobian(fPose, Eigen::VectorXd::Zero(6), h)), tol);

  auto fIntr = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
    return Model(p[0], p[1], p[2], p[3], cam.distortion()).project(cX);
  };
  const Eigen::Vector4d p0 = cam.intrinsics();
  EXPECT_LT(
      test::relativeError(
          dIntr, test::numericJacobian(fIntr, p0, p0.cwiseAbs() * 1e-6 + Eigen::Vector4d::Constant(1e-3))),
      tol);

  auto fDist = [&](const Eigen::VectorXd& q) -> Eigen::VectorXd {
    Model m = cam;
    m.setDistortion(Distortion::fromVector(q));
    return m.project(cX);
  };
  const Eigen::Vector4d q0 = cam.distortion().toVector();
  EXPECT_LT(
      test::relativeError(dDist, test::numericJacobian(fDist, q0, Eigen::Vector4d(1e-10, 1e-4, 1e-7, 1e-7))),
      tol);
}

TEST(ParallelProjection, ProjectsAsTheModelSays) {
  const ParallelProjection cam(8.97e6, 8.95e6, 512, 384);
  const Eigen::Vector2d uv = cam.project({10e-6, -5e-6, 4.9e-3});
  EXPECT_NEAR(uv.x(), 512 + 89.7, 1e-9);
  EXPECT_NEAR(uv.y(), 384 - 44.75, 1e-9);
  // Depth does not move a point.
  EXPECT_NEAR((cam.project({10e-6, -5e-6, 1.0}) - uv).norm(), 0, 1e-12);
}

TEST(ParallelProjection, BackProjectInvertsProjectWithDistortion) {
  const ParallelProjection cam(8.97e6, 8.95e6, 512, 384, kStrong);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(-55e-6, 55e-6);
  for (int i = 0; i < 100; ++i) {
    const double uy = U(rng), ux = U(rng);  // y first, as GCC ordered the arguments (a call's is unspecified)
    const Eigen::Vector3d X(ux, uy * 0.75, 5e-3);
    const Eigen::Vector2d xy = cam.backProject(cam.project(X));
    EXPECT_NEAR(xy.x(), X.x(), 1e-15);
    EXPECT_NEAR(xy.y(), X.y(), 1e-15);
  }
}

TEST(ParallelProjection, AnalyticJacobiansMatchNumeric) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-55e-6, 55e-6);
  for (const Distortion& d : {Distortion{}, kStrong}) {
    const ParallelProjection cam(8.97e6, 8.95e6, 512, 384, d);
    for (int i = 0; i < 20; ++i) checkJacobians(cam, drawnPoint(U, rng, 5e-3), 1e-6);
  }
}

TEST(PerspectiveProjection, AnalyticJacobiansMatchNumeric) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-0.1, 0.1);
  for (const Distortion& d : {Distortion{}, Distortion{-2e-8, 0.01, 4e-6, -3e-6}}) {
    const PerspectiveProjection cam(600, 610, 320, 240, d);
    for (int i = 0; i < 20; ++i) checkJacobians(cam, drawnPoint(U, rng, 0.8), 1e-6);
  }
}

TEST(PerspectiveProjection, AgreesWithVispCameraParameters) {
  const PerspectiveProjection cam(600, 610, 320, 240);
  const vpCameraParameters v = cam.toVisp();
  const Eigen::Vector3d X(0.05, -0.03, 0.7);
  double u, v_;
  // ViSP: u = u0 + px x
  u = v.get_u0() + v.get_px() * X.x() / X.z();
  v_ = v.get_v0() + v.get_py() * X.y() / X.z();
  const Eigen::Vector2d uv = cam.project(X);
  EXPECT_NEAR(uv.x(), u, 1e-9);
  EXPECT_NEAR(uv.y(), v_, 1e-9);
  const PerspectiveProjection back = PerspectiveProjection::fromVisp(v);
  EXPECT_NEAR((back.intrinsics() - cam.intrinsics()).norm(), 0, 1e-12);
  EXPECT_THROW(PerspectiveProjection(600, 600, 320, 240, Distortion{0, 0.01, 0, 0}).toVisp(), Error);
}

TEST(Projection, RejectsNonPositiveScale) {
  EXPECT_THROW(ParallelProjection(0, 1), Error);
  EXPECT_THROW(PerspectiveProjection(-1, 1, 0, 0), Error);
}

}  // namespace
}  // namespace semvs
