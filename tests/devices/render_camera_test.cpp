// The renderer images through the library's camera model (RenderGeometry::camera): a plane point lands
// where CameraModel::project puts it, under parallel and perspective projection, and the simulated SEM's
// camera() is the very model its frames are rendered with.

#include "semvs/devices/sim/simulated_sem.hpp"

#include "devices/sim/render_plane.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

constexpr double kW0 = 5e-3;

// cMs = cMf FMp, cMf = Rx(180 deg) at (0, 0, W0) (docs/frames.md).
vpHomogeneousMatrix cMsFor(const StagePose& pose) {
  return vpHomogeneousMatrix(0, 0, kW0, kPi, 0, 0) * toHomogeneous(pose);
}

SemSettings quietSettings(CameraModelKind kind) {
  SemSettings s;
  s.noise_scale = 0;
  s.drift_speed = 0;
  s.projection = kind;
  if (kind == CameraModelKind::kPerspective) {
    // A wide field seen from close by: a 20 deg tilt then moves a point at 600 um from the axis by about
    // 10 % of its distance to the projection centre, tens of pixels from where parallel projection puts it.
    s.magnification = 50;
    s.perspective_distance = 2e-3;
  }
  return s;
}

Eigen::Vector3d inSem(const vpHomogeneousMatrix& cMs, double sx, double sy) {
  vpColVector sX(4);
  sX[0] = sx, sX[1] = sy, sX[2] = 0, sX[3] = 1;
  const vpColVector cX = cMs * sX;
  return {cX[0], cX[1], cX[2]};
}

// The renderer's geometry built from the simulator's public answers alone.
RenderGeometry geometryOf(const SimulatedSem& sem) {
  RenderGeometry g;
  g.camera = sem.camera();
  g.camera_z = g.camera.kind == CameraModelKind::kPerspective ? sem.projectionCentreZ() : 0.0;
  g.beam = beamModelFromSettings(sem.settings());
  g.focus_z = sem.workingDistance();
  return g;
}

// The renderer's geometry before it took a CameraModel, from the scene: px, py in pixels per metre, u0, v0
// the image centre, a perspective projection centre at cZ = centre_z = W0 - perspective_distance with px, py
// holding on the plane cZ = reference_z = W0 (so K = diag(px, py) (reference_z - centre_z) applied to
// cX - (0, 0, centre_z)); blur sigma = sqrt(d0^2 + (2 alpha dz)^2) / 2.3548 sqrt(px py), alpha = A / (2 W),
// d0 = probe_size or half a pixel 1 / sqrt(px py). Written in RenderGeometry's terms.
RenderGeometry formerGeometry(const SemSettings& s, double W0) {
  const double px = s.pxPerMetre(), py = s.pyPerMetre();
  const bool perspective = s.projection == CameraModelKind::kPerspective;
  const double centre_z = W0 - s.perspective_distance, reference_z = W0;
  RenderGeometry g;
  g.camera.kind = s.projection;
  g.camera.width = s.width;
  g.camera.height = s.height;
  g.camera.u0 = (s.width - 1) / 2.0;
  g.camera.v0 = (s.height - 1) / 2.0;
  g.camera.px = perspective ? px * (reference_z - centre_z) : px;
  g.camera.py = perspective ? py * (reference_z - centre_z) : py;
  g.camera_z = perspective ? centre_z : 0.0;
  g.beam.alpha = s.aperture / (2 * s.working_distance);
  g.beam.pixel_size = 1 / std::sqrt(px * py);
  g.beam.probe_size = s.probe_size > 0 ? s.probe_size : 0.5 / std::sqrt(px * py);
  g.focus_z = s.working_distance;
  return g;
}

// Black texture with one Gaussian spot (sigma `spot` texels) centred on the sample point (sx, sy).
std::shared_ptr<const SampleTexture> spotTexture(int side, double texel, double sx, double sy, double spot) {
  cv::Mat img(side, side, CV_32F);
  const double ci = sx / texel + side / 2.0 - 0.5, cj = -sy / texel + side / 2.0 - 0.5;
  for (int j = 0; j < side; ++j)
    for (int i = 0; i < side; ++i)
      img.at<float>(j, i) =
          static_cast<float>(std::exp(-0.5 * ((i - ci) * (i - ci) + (j - cj) * (j - cj)) / (spot * spot)));
  return makeRasterTexture(img, texel);
}

// Intensity centroid of the image over a (2 r + 1)^2 window around `at`, the window's minimum taken off.
Eigen::Vector2d centroid(const cv::Mat& img, const Eigen::Vector2d& at, int r) {
  const int u0 = static_cast<int>(std::lround(at.x())), v0 = static_cast<int>(std::lround(at.y()));
  const cv::Mat w = img(cv::Rect(u0 - r, v0 - r, 2 * r + 1, 2 * r + 1));
  double lo;
  cv::minMaxLoc(w, &lo);
  double sum = 0, su = 0, sv = 0;
  for (int v = 0; v < w.rows; ++v)
    for (int u = 0; u < w.cols; ++u) {
      const double x = w.at<float>(v, u) - lo;
      sum += x, su += x * (u0 - r + u), sv += x * (v0 - r + v);
    }
  return {su / sum, sv / sum};
}

// ---------------------------------------------------------------------------------------------------
TEST(RenderCamera, DepthAtIsTheDepthOfThePlanePointTheCameraModelProjectsThere) {
  for (const CameraModelKind kind : {CameraModelKind::kParallel, CameraModelKind::kPerspective}) {
    const SemSettings s = quietSettings(kind);
    SimulatedSem sem(s, makeRasterTexture(cv::Mat(8, 8, CV_32F, cv::Scalar(0.5)), 1e-6),
                     std::make_shared<SimulatedClock>(), [](double) { return cMsFor({}); });
    const RenderGeometry g = geometryOf(sem);
    const double field = s.width / s.pxPerMetre();  // the image's width on the sample, metres
    double worst = 0;
    for (const StagePose& pose : {StagePose{}, StagePose{1e-6, -2e-6, 3e-6, 5, -12, 30},
                                  StagePose{-4e-6, 1e-6, -2e-6, -20, 8, -70}}) {
      const vpHomogeneousMatrix cMs = cMsFor(pose);
      for (const double a : {-0.4, 0.0, 0.3})
        for (const double b : {-0.3, 0.1, 0.35}) {
          const Eigen::Vector3d cX = inSem(cMs, a * field, b * field);
          const Eigen::Vector2d uv = g.camera.project(cX - Eigen::Vector3d(0, 0, g.camera_z));
          double z;
          ASSERT_TRUE(PlaneRenderer::depthAt(g, cMs, uv.x(), uv.y(), &z)) << toString(kind);
          worst = std::max(worst, std::abs(z - cX.z()));
        }
    }
    std::printf("%s: largest |depthAt - cZ| at the projected pixel %.3g m\n", toString(kind), worst);
    EXPECT_LT(worst, 1e-14) << toString(kind);
  }
}

TEST(RenderCamera, RenderedSpotLandsWhereTheSimulatorsCameraProjectsIt) {
  for (const CameraModelKind kind : {CameraModelKind::kParallel, CameraModelKind::kPerspective}) {
    const SemSettings s = quietSettings(kind);
    const double pixel = 1 / s.pxPerMetre();
    // The spot 300 px right of and 200 px above the axis, 2.5 px across (sigma), on a texture wider than
    // the field.
    const double sx = 300 * pixel, sy = 200 * pixel, texel = pixel / 2;
    const auto tex = spotTexture(2400, texel, sx, sy, 5);
    const vpHomogeneousMatrix cMs = cMsFor({0, 0, -4e-6 * 1000 / s.magnification, 4, 20, 10});
    SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), [cMs](double) { return cMs; });
    const CameraModel camera = sem.camera();
    const double centre_z = kind == CameraModelKind::kPerspective ? sem.projectionCentreZ() : 0.0;
    const Eigen::Vector3d cX = inSem(cMs, sx, sy);
    const Eigen::Vector2d predicted = camera.project(cX - Eigen::Vector3d(0, 0, centre_z));
    cv::Mat img;
    sem.renderNoiseFree(cMs, &img);
    const Eigen::Vector2d measured = centroid(img, predicted, 14);
    // What the other projection would say: the test tells them apart.
    const ParallelProjection parallel(s.pxPerMetre(), s.pyPerMetre(), sem.u0(), sem.v0());
    const double gap = (parallel.project(cX) - predicted).norm();
    std::printf("%s: spot at (%.3f, %.3f), camera model (%.3f, %.3f), %.3f px off; parallel's %.2f px away\n",
                toString(kind), measured.x(), measured.y(), predicted.x(), predicted.y(),
                (measured - predicted).norm(), gap);
    EXPECT_LT((measured - predicted).norm(), 0.05) << toString(kind);
    if (kind == CameraModelKind::kPerspective) {
      EXPECT_GT(gap, 10.0);
    }
  }
}

TEST(RenderCamera, SimulatorFramesAreThoseOfTheFormerGeometryBitForBit) {
  // The simulator's frames (parallel, perspective, px != py; tilted, so over several rungs of the blur
  // ladder) are the renderer's for the former geometry, bit for bit, and camera() is its camera.
  for (const int c : {0, 1, 2}) {
    const CameraModelKind kind = c == 1 ? CameraModelKind::kPerspective : CameraModelKind::kParallel;
    SemSettings s = quietSettings(kind);
    if (c == 2) {
      s.px = 9.4e6;
      s.py = 8.6e6;
    }
    s.aperture = 120e-6;
    const vpHomogeneousMatrix cMs = cMsFor({2e-6, 1e-6, 3e-6, 3, 9, 20});
    const auto tex = loadRasterTexture(test::dataPath("textures/gold.png"), 60e-9 * 1000 / s.magnification);
    SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), [cMs](double) { return cMs; });
    ASSERT_TRUE(sem.setWorkingDistance(kW0 + 0.5 * sem.depthOfField()));
    const RenderGeometry g = formerGeometry(sem.settings(), kW0);
    EXPECT_EQ(sem.camera().toString(), g.camera.toString());
    EXPECT_EQ(sem.camera().px, g.camera.px);
    EXPECT_EQ(sem.camera().py, g.camera.py);
    cv::Mat frame, direct;
    sem.renderNoiseFree(cMs, &frame);
    PlaneRenderer renderer;
    renderer.render(*tex->pyramid(), g, cMs, 0, g.height(), &direct, 255.0, 0.0);
    ASSERT_EQ(frame.size(), direct.size());
    EXPECT_EQ(cv::norm(frame, direct, cv::NORM_INF), 0.0)
        << toString(kind) << " px " << s.pxPerMetre() << " py " << s.pyPerMetre();
  }
}

TEST(RenderCamera, PerspectiveCameraHoldsTheScenesPixelScaleOnThePlaneOfTheFirstWorkingDistance) {
  const SemSettings s = quietSettings(CameraModelKind::kPerspective);
  SimulatedSem sem(s, makeRasterTexture(cv::Mat(8, 8, CV_32F, cv::Scalar(0.5)), 1e-6),
                   std::make_shared<SimulatedClock>(), [](double) { return cMsFor({}); });
  auto scaleAtW0 = [&](const CameraModel& c) {
    const Eigen::Vector3d X(0, 0, kW0 - sem.projectionCentreZ()), dX(10e-6, 10e-6, 0);
    return Eigen::Vector2d((c.project(X + dX) - c.project(X)).array() / dX.head<2>().array());
  };
  const CameraModel c = sem.camera();
  EXPECT_EQ(c.kind, CameraModelKind::kPerspective);
  EXPECT_NEAR(scaleAtW0(c).x(), s.pxPerMetre(), 1e-9 * s.pxPerMetre());
  EXPECT_NEAR(scaleAtW0(c).y(), s.pyPerMetre(), 1e-9 * s.pyPerMetre());
  EXPECT_EQ(c.u0, sem.u0());
  EXPECT_EQ(c.v0, sem.v0());
  EXPECT_EQ(c.width, s.width);
  EXPECT_EQ(c.height, s.height);
  EXPECT_TRUE(c.distortion.isZero());
  // Focusing does not move the projection; the magnification scales it.
  ASSERT_TRUE(sem.setWorkingDistance(kW0 + 200e-6));
  EXPECT_EQ(sem.camera().px, c.px);
  ASSERT_TRUE(sem.setMagnification(2 * s.magnification));
  EXPECT_NEAR(sem.camera().px, 2 * c.px, 1e-12 * c.px);
  EXPECT_THROW(sem.parallelCamera(), Error);
}

TEST(RenderCamera, ParallelCameraIsTheCameraOfAParallelScene) {
  SemSettings s = quietSettings(CameraModelKind::kParallel);
  s.px = 9.1e6, s.py = 8.8e6;
  SimulatedSem sem(s, makeRasterTexture(cv::Mat(8, 8, CV_32F, cv::Scalar(0.5)), 1e-6),
                   std::make_shared<SimulatedClock>(), [](double) { return cMsFor({}); });
  const CameraModel c = sem.camera(), p = sem.parallelCamera();
  EXPECT_EQ(c.toString(), p.toString());
  EXPECT_EQ(c.kind, CameraModelKind::kParallel);
  EXPECT_EQ(c.px, 9.1e6);
  EXPECT_EQ(c.py, 8.8e6);
}

TEST(RenderCamera, RendererRefusesADistortedCameraWithOneLine) {
  RenderGeometry g;
  g.camera.distortion.k = 1e-9;
  const TexturePyramid pyramid = TexturePyramid::build(cv::Mat(16, 16, CV_32F, cv::Scalar(0.5)), 1e-6, 0.5);
  PlaneRenderer renderer;
  cv::Mat out;
  const std::string e = test::errorOf([&] { renderer.render(pyramid, g, cMsFor({}), 0, g.height(), &out); });
  EXPECT_NE(e.find("RenderGeometry.camera.distortion"), std::string::npos) << e;
  EXPECT_NE(e.find("does not apply a distortion"), std::string::npos) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  double z;
  EXPECT_THROW(PlaneRenderer::depthAt(g, cMsFor({}), 0, 0, &z), Error);
  g.camera.distortion.k = 0;
  EXPECT_NO_THROW(renderer.render(pyramid, g, cMsFor({}), 0, g.height(), &out));
}

}  // namespace
}  // namespace semvs
