// CameraModel: the projections it delegates to, ViSP's pixel conversion, its Jacobians against central
// differences, its pyramid levels against cv::pyrDown, and its checks.
#include "semvs/camera/camera_model.hpp"
#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpMeterPixelConversion.h>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace semvs {
namespace {

// Ten times the magnitudes Cui & Marchand measured, so that every term matters numerically.
const Distortion kStrong{-5e-9, 0.03, 8e-6, -6e-6};

CameraModel parallelModel(const Distortion& d = kStrong) {
  return {CameraModelKind::kParallel, 8.97e6, 8.95e6, 511.5, 383.5, d, 1024, 768};
}

CameraModel perspectiveModel(const Distortion& d = kStrong) {
  return {CameraModelKind::kPerspective, 2200, 2150, 515, 380, d, 1024, 768};
}

// Points in the field of view of `m` (parallel: +-50 um around the axis; perspective: 20 mm away).
std::vector<Eigen::Vector3d> randomPoints(const CameraModel& m, unsigned seed, int n = 50) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Eigen::Vector3d> out;
  // z, y, x: one draw per statement, in the order GCC gave the arguments (a call's is unspecified).
  for (int i = 0; i < n; ++i) {
    const double uz = u(rng), uy = u(rng), ux = u(rng);
    if (m.kind == CameraModelKind::kParallel)
      out.emplace_back(50e-6 * ux, 40e-6 * uy, 5e-3 + 1e-4 * uz);
    else
      out.emplace_back(4e-3 * ux, 3e-3 * uy, 20e-3 + 2e-3 * uz);
  }
  return out;
}

template <class Projection>
void expectSameAsProjection(const CameraModel& m, const Projection& p) {
  for (const Eigen::Vector3d& X : randomPoints(m, 7)) {
    Eigen::Matrix<double, 2, 3> a1, b1;
    Eigen::Matrix<double, 2, 6> a2, b2;
    Eigen::Matrix<double, 2, 4> a3, b3, a4, b4;
    const Eigen::Vector2d a = m.project(X, &a1, &a2, &a3, &a4);
    const Eigen::Vector2d b = p.project(X, &b1, &b2, &b3, &b4);
    EXPECT_EQ(a, b);
    EXPECT_EQ(m.project(X), p.project(X));
    EXPECT_EQ(a1, b1);
    EXPECT_EQ(a2, b2);
    EXPECT_EQ(a3, b3);
    EXPECT_EQ(a4, b4);
    EXPECT_EQ(m.backProject(a), p.backProject(a));
  }
}

TEST(CameraModel, ParallelProjectsAsParallelProjection) {
  const CameraModel m = parallelModel();
  expectSameAsProjection(m, ParallelProjection(m.px, m.py, m.u0, m.v0, m.distortion));
}

TEST(CameraModel, PerspectiveProjectsAsPerspectiveProjection) {
  const CameraModel m = perspectiveModel();
  expectSameAsProjection(m, PerspectiveProjection(m.px, m.py, m.u0, m.v0, m.distortion));
}

TEST(CameraModel, PerspectiveWithoutDistortionEqualsVispMeterPixelConversion) {
  const CameraModel m = perspectiveModel({});
  const vpCameraParameters cam(m.px, m.py, m.u0, m.v0);
  double worst = 0;
  for (const Eigen::Vector3d& X : randomPoints(m, 11, 200)) {
    double u = 0, v = 0;
    vpMeterPixelConversion::convertPoint(cam, X.x() / X.z(), X.y() / X.z(), u, v);
    worst = std::max(worst, (m.project(X) - Eigen::Vector2d(u, v)).norm());
  }
  EXPECT_LT(worst, 1e-10);
}

TEST(CameraModel, BackProjectInvertsProject) {
  for (const CameraModel& m : {parallelModel(), perspectiveModel()}) {
    for (const Eigen::Vector3d& X : randomPoints(m, 3)) {
      const Eigen::Vector2d xy = m.backProject(m.project(X));
      const Eigen::Vector2d expected =
          m.kind == CameraModelKind::kParallel ? X.head<2>() : Eigen::Vector2d(X.head<2>() / X.z());
      EXPECT_LT((xy - expected).norm(), 1e-9 * expected.norm()) << toString(m.kind);
    }
  }
}

void expectJacobiansMatchCentralDifferences(const CameraModel& m) {
  for (const Eigen::Vector3d& X : randomPoints(m, 5, 10)) {
    Eigen::Matrix<double, 2, 3> dPoint;
    Eigen::Matrix<double, 2, 6> dPose;
    Eigen::Matrix<double, 2, 4> dIntr, dDist;
    m.project(X, &dPoint, &dPose, &dIntr, &dDist);
    const double s = X.norm();
    auto fPoint = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd { return m.project(Eigen::Vector3d(p)); };
    EXPECT_LT(
        test::relativeError(dPoint, test::numericJacobian(fPoint, X, Eigen::Vector3d::Constant(s * 1e-5))),
        1e-6);
    auto fPose = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
      const Eigen::Vector3d w = d.tail<3>();
      const double angle = w.norm();
      const Eigen::Matrix3d R =
          angle > 0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
      return m.project(R * X + d.head<3>());
    };
    Eigen::VectorXd h(6);
    h << s * 1e-5, s * 1e-5, s * 1e-5, 1e-5, 1e-5, 1e-5;
    EXPECT_LT(test::relativeError(dPose, test::numericJacobian(fPose, Eigen::VectorXd::Zero(6), h)), 1e-6);
    auto fIntr = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
      CameraModel c = m;
      c.px = p[0], c.py = p[1], c.u0 = p[2], c.v0 = p[3];
      return c.project(X);
    };
    const Eigen::Vector4d p0(m.px, m.py, m.u0, m.v0);
    EXPECT_LT(test::relativeError(dIntr, test::numericJacobian(fIntr, p0, p0.cwiseAbs() * 1e-6)), 1e-6);
    auto fDist = [&](const Eigen::VectorXd& q) -> Eigen::VectorXd {
      CameraModel c = m;
      c.distortion = Distortion::fromVector(q);
      return c.project(X);
    };
    const Eigen::Vector4d q0 = m.distortion.toVector();
    EXPECT_LT(test::relativeError(dDist, test::numericJacobian(fDist, q0, q0.cwiseAbs() * 1e-4)), 1e-6);
  }
}

TEST(CameraModel, ParallelJacobiansMatchCentralDifferences) {
  expectJacobiansMatchCentralDifferences(parallelModel());
}

TEST(CameraModel, PerspectiveJacobiansMatchCentralDifferences) {
  expectJacobiansMatchCentralDifferences(perspectiveModel());
}

// Level L of a cv::pyrDown pyramid of the image I(u, v) = u + 1000 v holds, at each pixel, the level-0
// coordinates of that pixel's centre (pyrDown's blur keeps linear functions away from the border): the
// level-L model must put a point where level 0 puts it.
TEST(CameraModel, AtLevelMatchesPyrDownGeometry) {
  const CameraModel m = parallelModel();
  cv::Mat level(m.height, m.width, CV_64F);
  for (int r = 0; r < level.rows; ++r)
    for (int c = 0; c < level.cols; ++c) level.at<double>(r, c) = c + 1000.0 * r;
  for (int L = 1; L <= 3; ++L) {
    cv::Mat down;
    cv::pyrDown(level, down);
    level = down;
    const CameraModel mL = m.atLevel(L);
    EXPECT_EQ(static_cast<int>(mL.width), level.cols) << "level " << L;
    EXPECT_EQ(static_cast<int>(mL.height), level.rows) << "level " << L;
    for (const Eigen::Vector3d& X : randomPoints(m, 13)) {
      const Eigen::Vector2d uv0 = m.project(X), uvL = mL.project(X);
      // Bilinear interpolation of the (linear) level-L image at the level-L projection.
      const int c = static_cast<int>(std::floor(uvL.x())), r = static_cast<int>(std::floor(uvL.y()));
      ASSERT_TRUE(c >= 2 && r >= 2 && c + 3 < level.cols && r + 3 < level.rows);
      const double fx = uvL.x() - c, fy = uvL.y() - r;
      auto at = [&](int rr, int cc) { return level.at<double>(rr, cc); };
      const double value = (1 - fy) * ((1 - fx) * at(r, c) + fx * at(r, c + 1)) +
                           fy * ((1 - fx) * at(r + 1, c) + fx * at(r + 1, c + 1));
      EXPECT_NEAR(value, uv0.x() + 1000.0 * uv0.y(), 1e-6) << "level " << L;
      // The whole model, distortion included, is level 0 scaled by 2^-L.
      EXPECT_LT((uvL - std::ldexp(1.0, -L) * uv0).norm(), 1e-9) << "level " << L;
    }
  }
}

TEST(CameraModel, AtLevelZeroIsTheModel) {
  const CameraModel m = perspectiveModel(), m0 = m.atLevel(0);
  EXPECT_EQ(m0.toString(), m.toString());
  EXPECT_THROW(m.atLevel(-1), Error);
}

TEST(CameraModel, ValidateNamesTheBadField) {
  struct Case {
    const char* field;
    std::function<void(CameraModel*)> spoil;
  };
  const std::vector<Case> cases = {
      {"px", [](CameraModel* m) { m->px = 0; }},
      {"py", [](CameraModel* m) { m->py = NAN; }},
      {"u0", [](CameraModel* m) { m->u0 = INFINITY; }},
      {"v0", [](CameraModel* m) { m->v0 = NAN; }},
      {"distortion.k", [](CameraModel* m) { m->distortion.k = NAN; }},
      {"distortion.s2", [](CameraModel* m) { m->distortion.s2 = -INFINITY; }},
      {"width", [](CameraModel* m) { m->width = 0; }},
      {"height", [](CameraModel* m) { m->height = 0; }},
  };
  EXPECT_NO_THROW(parallelModel().validate());
  for (const Case& c : cases) {
    CameraModel m = parallelModel();
    c.spoil(&m);
    const std::string e = test::errorOf([&] { m.validate(); });
    EXPECT_NE(e.find(std::string(" ") + c.field + " "), std::string::npos) << c.field << ": " << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

TEST(CameraModel, ToStringIsOneLineWithKindSizeAndUnits) {
  const std::string p = parallelModel().toString(), q = perspectiveModel({}).toString();
  EXPECT_EQ(p.find('\n'), std::string::npos);
  EXPECT_EQ(p.rfind("parallel 1024x768 px 8970000 px/m", 0), 0u) << p;
  EXPECT_EQ(q.rfind("perspective 1024x768 px 2200 px ", 0), 0u) << q;
}

TEST(CameraModel, KindNamesParseBack) {
  for (CameraModelKind k : {CameraModelKind::kParallel, CameraModelKind::kPerspective})
    EXPECT_EQ(parseCameraModelKind(toString(k)), k);
  EXPECT_NE(test::errorOf([] { parseCameraModelKind("fisheye"); }).find("expected parallel or perspective"),
            std::string::npos);
}

}  // namespace
}  // namespace semvs
