// The simulated SEM against its specified numbers (docs/simulated-sem.md): projection (chessboard corners),
// Table 1 noise and frame time, sharpness against focus, a tilted sample's sharp band, motion during the
// scan, limits and faults.

#include "semvs/devices/sim/simulated_sem.hpp"

#include "devices/sim/render_plane.hpp"
#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/features/defocus.hpp"
#include "semvs/features/sharpness.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

constexpr double kW0 = 5e-3;

SemSettings quietSettings() {
  SemSettings s;
  s.noise_scale = 0;
  s.drift_speed = 0;
  return s;
}

// Sample pose for a stage pose (docs/frames.md): cMs = cMf FMp, cMf = Rx(180 deg) at (0, 0, W0).
vpHomogeneousMatrix cMsFor(const StagePose& pose, double W0 = kW0) {
  return vpHomogeneousMatrix(0, 0, W0, kPi, 0, 0) * toHomogeneous(pose);
}

SamplePoseProvider fixed(const vpHomogeneousMatrix& M) {
  return [M](double) { return M; };
}

std::shared_ptr<const SampleTexture> goldTexture() {
  static auto tex = loadRasterTexture(test::dataPath("textures/gold.png"), 60e-9);
  return tex;
}

std::shared_ptr<const SampleTexture> flatTexture(double grey01) {
  return makeRasterTexture(cv::Mat(64, 64, CV_32F, cv::Scalar(grey01)), 1e-6);
}

// ---------------------------------------------------------------------------------------------------
TEST(ScanTable, Table1AndItsInterpolation) {
  const int speeds[] = {1, 2, 3, 5, 8};
  const double cycle[] = {0.057, 0.220, 0.380, 1.400, 10.600}, sd[] = {41.90, 34.67, 26.78, 13.81, 5.08};
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(scanCycleTime(speeds[i]), cycle[i], 1e-12);
    EXPECT_NEAR(scanNoiseStd(speeds[i]), sd[i], 1e-12);
  }
  EXPECT_NEAR(scanCycleTime(4), std::sqrt(0.380 * 1.400), 1e-12);
  EXPECT_NEAR(scanCycleTime(6), std::pow(1.4, 2.0 / 3) * std::pow(10.6, 1.0 / 3), 1e-12);
  EXPECT_NEAR(scanNoiseStd(4), (26.78 + 13.81) / 2, 1e-12);
  EXPECT_NEAR(scanNoiseStd(7), 13.81 / 3 + 2 * 5.08 / 3, 1e-12);
  for (int s = 1; s < 8; ++s) {
    EXPECT_LT(scanCycleTime(s), scanCycleTime(s + 1));
    EXPECT_GT(scanNoiseStd(s), scanNoiseStd(s + 1));
  }
  EXPECT_THROW(scanCycleTime(0), Error);
  EXPECT_THROW(scanNoiseStd(9), Error);
}

TEST(SimulatedSem, NoiseStdAndFrameTimeMatchTable1OnAFlatTexture) {
  auto clock = std::make_shared<SimulatedClock>(100.0);
  SemSettings s;
  s.drift_speed = 0;
  SimulatedSem sem(s, flatTexture(128 / 255.0), clock, fixed(cMsFor({})));
  for (int speed : {1, 2, 3, 5, 8}) {
    ASSERT_TRUE(sem.setScanSpeed(speed));
    EXPECT_NEAR(sem.frameTime(), scanCycleTime(speed), 1e-12);
    const double before = clock->now();
    Frame f;
    ASSERT_TRUE(sem.acquire(&f));
    EXPECT_NEAR(clock->now() - before, scanCycleTime(speed), 1e-9) << "speed " << speed;
    EXPECT_NEAR(f.timestamp, clock->now(), 1e-12);
    EXPECT_NEAR(f.scan_start, before, 1e-12);
    EXPECT_EQ(f.scan_speed, speed);
    cv::Scalar mean, sd;
    cv::meanStdDev(asMat(f.image), mean, sd);
    const double expected = scanNoiseStd(speed);
    std::printf("speed %d: cycle %.3f s, noise std %.2f (Table 1: %.2f, %+.2f %%), mean %.2f\n", speed,
                clock->now() - before, sd[0], expected, 100 * (sd[0] / expected - 1), mean[0]);
    EXPECT_NEAR(sd[0] / expected, 1.0, 0.05) << "speed " << speed;
    EXPECT_NEAR(mean[0], 128.0, 0.5);
  }
}

TEST(SimulatedSem, NoiseIsGaussianDeterministicAndSignalDependentAtShortDwell) {
  auto frameAt = [](double grey, int speed, uint64_t seed, int frames = 1, double scale = 1.0) {
    SemSettings s;
    s.noise_scale = scale;
    s.width = 256;
    s.height = 192;
    s.scan_speed = speed;
    s.seed = seed;
    s.drift_speed = 0;
    SimulatedSem sem(s, flatTexture(grey / 255.0), std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
    Frame f;
    for (int i = 0; i < frames; ++i) sem.acquire(&f);
    return asMat(f.image).clone();
  };
  const cv::Mat a = frameAt(128, 5, 1), b = frameAt(128, 5, 1), c = frameAt(128, 5, 2),
                d = frameAt(128, 5, 1, 2);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);  // same seed, same frame
  EXPECT_GT(cv::norm(a, c, cv::NORM_L1), 0.0);
  EXPECT_GT(cv::norm(a, d, cv::NORM_L1), 0.0);  // the next frame has new noise
  // Kurtosis of a Gaussian is 3.
  cv::Mat f;
  a.convertTo(f, CV_64F);
  f -= cv::mean(f)[0];
  const double m2 = cv::mean(f.mul(f))[0], m4 = cv::mean(f.mul(f).mul(f.mul(f)))[0];
  EXPECT_NEAR(m4 / (m2 * m2), 3.0, 0.15);
  // At speed 1 part of the variance grows with the signal; at speed 5 none does.
  auto sdOf = [](const cv::Mat& m) {
    cv::Scalar mu, sd;
    cv::meanStdDev(m, mu, sd);
    return sd[0];
  };
  // (A third of Table 1's std, so that 0 and 255 are more than 4 std away from the greys compared.)
  const double f1 = scanSignalNoiseFraction(1);
  EXPECT_GT(f1, 0.0);
  EXPECT_NEAR(sdOf(frameAt(190, 1, 3, 1, 0.3)) / sdOf(frameAt(60, 1, 3, 1, 0.3)),
              ((1 - f1) + f1 * 190 / 127.5) / ((1 - f1) + f1 * 60 / 127.5), 0.03);
  EXPECT_NEAR(sdOf(frameAt(190, 5, 3, 1, 0.3)) / sdOf(frameAt(60, 5, 3, 1, 0.3)), 1.0, 0.03);
}

// ---------------------------------------------------------------------------------------------------
// Corner measurement: blur with a symmetric kernel (a chessboard corner is a point of symmetry, so the
// saddle does not move) and refine with cv::cornerSubPix from a guess 0.9 px off.
std::vector<cv::Point2f> measureCorners(const cv::Mat& img, const std::vector<cv::Point2f>& model) {
  cv::Mat blurred;
  cv::GaussianBlur(img, blurred, cv::Size(0, 0), 1.2);
  std::vector<cv::Point2f> pts;
  for (const auto& p : model) pts.emplace_back(p.x + 0.6f, p.y - 0.67f);
  cv::cornerSubPix(blurred, pts, cv::Size(7, 7), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 200, 1e-5));
  return pts;
}

// Plane point seen at a pixel under parallel projection: an independent check of the renderer's maths.
bool pixelToSample(const vpHomogeneousMatrix& cMs, double px, double py, double u0, double v0, double u,
                   double v, double* a, double* b) {
  const double X = (u - u0) / px - cMs[0][3], Y = (v - v0) / py - cMs[1][3];
  const double m00 = cMs[0][0], m01 = cMs[0][1], m10 = cMs[1][0], m11 = cMs[1][1];
  const double det = m00 * m11 - m01 * m10;
  if (std::abs(det) < 1e-9) return false;
  *a = (m11 * X - m01 * Y) / det;
  *b = (-m10 * X + m00 * Y) / det;
  return true;
}

TEST(SimulatedSem, ChessboardCornersAgreeWithTheParallelModel) {
  PatternSpec spec;  // 9 x 7 inner corners, 5 um
  auto tex = makePatternTexture(spec);
  const auto object = patternPoints(spec);
  SemSettings s = quietSettings();
  SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  const ParallelProjection model(s.pxPerMetre(), s.pyPerMetre(), sem.u0(), sem.v0());
  const StagePose poses[] = {{0.13e-6, -0.27e-6, 0, 0, 0, 0},
                             {1.1e-6, 0.4e-6, 0, 0, 0, 17},
                             {-0.7e-6, 1.3e-6, 0, 5, 0, 33},
                             {0.2e-6, -0.9e-6, 1e-6, 0, 8, 40},
                             {2.3e-6, 0.55e-6, -2e-6, -6, 4, 10}};
  double sum2 = 0, ref_sum2 = 0;
  int n = 0;
  for (const StagePose& pose : poses) {
    const vpHomogeneousMatrix cMs = cMsFor(pose);
    cv::Mat img;
    sem.renderNoiseFree(cMs, &img);
    std::vector<cv::Point2f> predicted;
    for (const auto& P : object) {
      vpColVector sX(4);
      sX[0] = P.x, sX[1] = P.y, sX[2] = 0, sX[3] = 1;
      const vpColVector cX = cMs * sX;
      const Eigen::Vector2d uv = model.project({cX[0], cX[1], cX[2]});
      predicted.emplace_back(static_cast<float>(uv.x()), static_cast<float>(uv.y()));
    }
    const auto measured = measureCorners(img, predicted);
    double view2 = 0;
    if (std::getenv("SEMVS_DEBUG_CORNERS"))
      for (size_t i = 0; i < measured.size(); i += 10)
        std::printf("  corner %zu: model (%.3f, %.3f) measured (%.3f, %.3f)\n", i, predicted[i].x,
                    predicted[i].y, measured[i].x, measured[i].y);
    for (size_t i = 0; i < measured.size(); ++i) {
      const double e2 =
          std::pow(measured[i].x - predicted[i].x, 2) + std::pow(measured[i].y - predicted[i].y, 2);
      view2 += e2;
      sum2 += e2;
      ++n;
    }
    // The same measurement on an independent reference: each pixel the analytic pattern averaged over the
    // pixel's footprint (16 x 16 jittered points: a regular grid would quantize edge positions to 1/16 px),
    // in 41 x 41 windows around the corners.
    double ref2 = 0;
    uint64_t state = 12345;
    auto jitter = [&state]() {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      return (state >> 11) * (1.0 / 9007199254740992.0);
    };
    for (size_t i = 0; i < predicted.size(); ++i) {
      const int cu = static_cast<int>(std::round(predicted[i].x)),
                cv0 = static_cast<int>(std::round(predicted[i].y));
      cv::Mat patch(41, 41, CV_32F);
      for (int r = 0; r < 41; ++r)
        for (int c = 0; c < 41; ++c) {
          double acc = 0;
          for (int sj = 0; sj < 16; ++sj)
            for (int si = 0; si < 16; ++si) {
              double a, b;
              ASSERT_TRUE(pixelToSample(cMs, s.pxPerMetre(), s.pyPerMetre(), sem.u0(), sem.v0(),
                                        cu - 20 + c - 0.5 + (si + jitter()) / 16,
                                        cv0 - 20 + r - 0.5 + (sj + jitter()) / 16, &a, &b));
              acc += tex->sample(a, b, 0);
            }
          patch.at<float>(r, c) = static_cast<float>(255 * acc / 256);
        }
      const cv::Point2f local(predicted[i].x - (cu - 20), predicted[i].y - (cv0 - 20));
      const auto m = measureCorners(patch, {local});
      ref2 += std::pow(m[0].x - local.x, 2) + std::pow(m[0].y - local.y, 2);
    }
    ref_sum2 += ref2;
    std::printf("rz %4.1f rx %4.1f ry %4.1f deg: corner RMS %.4f px (reference image %.4f px)\n", pose.rz_deg,
                pose.rx_deg, pose.ry_deg, std::sqrt(view2 / measured.size()),
                std::sqrt(ref2 / predicted.size()));
  }
  const double rms = std::sqrt(sum2 / n), ref_rms = std::sqrt(ref_sum2 / n);
  std::printf(
      "chessboard corners, %d corners in %zu views: RMS %.4f px; the measurement on the reference: %.4f px\n",
      n, std::size(poses), rms, ref_rms);
  EXPECT_LT(ref_rms, 0.02) << "the corner measurement itself is biased";
  EXPECT_LT(rms, 0.05);
}

TEST(SimulatedSem, ChessboardCornersAgreeWithThePerspectiveModelAtLowMagnification) {
  PatternSpec spec;
  spec.spacing = 50e-6;
  auto tex = makePatternTexture(spec);
  const auto object = patternPoints(spec);
  SemSettings s = quietSettings();
  s.magnification = 100;
  s.projection = CameraModelKind::kPerspective;
  s.perspective_distance = 20e-3;
  SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  const double D = s.perspective_distance;
  const PerspectiveProjection model(s.pxPerMetre() * D, s.pyPerMetre() * D, sem.u0(), sem.v0());
  const ParallelProjection parallel(s.pxPerMetre(), s.pyPerMetre(), sem.u0(), sem.v0());
  const vpHomogeneousMatrix cMs = cMsFor({20e-6, -10e-6, 0, 6, 8, 25});
  cv::Mat img;
  sem.renderNoiseFree(cMs, &img);
  std::vector<cv::Point2f> predicted;
  double parallel_gap = 0;
  for (const auto& P : object) {
    vpColVector sX(4);
    sX[0] = P.x, sX[1] = P.y, sX[2] = 0, sX[3] = 1;
    const vpColVector cX = cMs * sX;
    const Eigen::Vector3d X(cX[0], cX[1], cX[2] - sem.projectionCentreZ());
    const Eigen::Vector2d uv = model.project(X);
    predicted.emplace_back(static_cast<float>(uv.x()), static_cast<float>(uv.y()));
    parallel_gap = std::max(parallel_gap, (parallel.project({cX[0], cX[1], cX[2]}) - uv).norm());
  }
  const auto measured = measureCorners(img, predicted);
  double sum2 = 0;
  for (size_t i = 0; i < measured.size(); ++i)
    sum2 += std::pow(measured[i].x - predicted[i].x, 2) + std::pow(measured[i].y - predicted[i].y, 2);
  const double rms = std::sqrt(sum2 / measured.size());
  std::printf("perspective at 100x: corner RMS %.4f px (parallel model off by up to %.2f px)\n", rms,
              parallel_gap);
  EXPECT_GT(parallel_gap, 0.5);  // the check can tell the two projections apart
  EXPECT_LT(rms, 0.05);
}

// ---------------------------------------------------------------------------------------------------
TEST(SimulatedSem, SharpnessPeaksAtFocusAndFallsMonotonicallyToTenDof) {
  SemSettings s = quietSettings();
  // The sample sits 7.3 um below pose zero's focus plane, off the sweep grid.
  const double z_sample = kW0 + 7.3e-6;
  SimulatedSem sem(s, goldTexture(), std::make_shared<SimulatedClock>(),
                   fixed(cMsFor({0, 0, kW0 - z_sample, 0, 0, 0})));
  const double dof = sem.depthOfField();
  EXPECT_NEAR(dof, 2 * 1e-4 * 5e-3 / (30e-6 * 1000), 1e-12);
  EXPECT_NEAR(sem.sampleFocusDistance(0), z_sample, 1e-12);
  // Working distances on a grid anchored at W0, so the sample's focus is between grid points: fine steps
  // (DOF / 40) within half a DOF of W0 + 7.3 um, then DOF / 4 out to 10 DOF. dz is W - z_sample.
  std::vector<double> dz;
  const double off = kW0 - z_sample;  // -7.3 um: W = W0 + i DOF / 40 puts dz at off + i DOF / 40
  for (double x = -10 * dof; x < -0.5 * dof - 1e-12; x += dof / 4) dz.push_back(x);
  for (int i = -100; i <= 100; ++i) {
    const double x = off + i * dof / 40;
    if (std::abs(x) <= 0.5 * dof) dz.push_back(x);
  }
  for (double x = 0.5 * dof + dof / 4; x <= 10 * dof + 1e-12; x += dof / 4) dz.push_back(x);
  for (SharpnessMeasure m : {SharpnessMeasure::kNormalizedVariance, SharpnessMeasure::kGradientEnergy}) {
    std::vector<double> value;
    cv::Mat img;
    for (double d : dz) {
      ASSERT_TRUE(sem.setWorkingDistance(z_sample + d));
      sem.renderNoiseFree(cMsFor({0, 0, kW0 - z_sample, 0, 0, 0}), &img);
      value.push_back(sharpness(m, img));
    }
    const size_t best = std::max_element(value.begin(), value.end()) - value.begin();
    ASSERT_GT(best, 0u);
    ASSERT_LT(best + 1, value.size());
    // Vertex of the parabola through the best sample and its neighbours.
    const double y0 = value[best - 1], y1 = value[best], y2 = value[best + 1];
    const double h = dz[best + 1] - dz[best];
    const double peak = dz[best] + 0.5 * h * (y0 - y2) / (y0 - 2 * y1 + y2);
    std::printf(
        "%s: best sample at %+.3f um, parabola peak at focus error %+.4f um (DOF %.2f um, DOF/20 = %.2f um);"
        " S(peak) / S(+10 DOF) = %.1f\n",
        toString(m), dz[best] * 1e6, peak * 1e6, dof * 1e6, dof / 20 * 1e6, y1 / value.back());
    EXPECT_LT(std::abs(peak), dof / 20);
    for (size_t i = best; i + 1 < value.size(); ++i) EXPECT_LT(value[i + 1], value[i]) << "dz " << dz[i + 1];
    for (size_t i = best; i > 0; --i) EXPECT_LT(value[i - 1], value[i]) << "dz " << dz[i - 1];
    // A meaningful sweep: sharpness falls by a large factor over 10 DOF.
    EXPECT_GT(y1 / value.back(), 3.0);
    EXPECT_GT(y1 / value.front(), 3.0);
  }
}

TEST(SimulatedSem, BlurOfAFrontalPlaneIsTheBeamDiameter) {
  // An edge (a half-black texture) blurred at several focus errors: the edge's spread (second moment
  // of its derivative) must be the beam's sigma^2 plus the small, known in-focus part.
  cv::Mat half(64, 512, CV_32F, cv::Scalar(1.0));
  half(cv::Rect(0, 0, 256, 64)).setTo(0.0);
  auto tex = makeRasterTexture(half, 0.5e-6);  // 256 um wide: its far edges stay out of the 256 px frame
  SemSettings s = quietSettings();
  s.width = 256;
  s.height = 64;
  SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  const double dof = sem.depthOfField();
  BeamModel g;  // the beam at kW0 (alpha set per working distance below), probe half a pixel
  g.pixel_size = 1 / s.pxPerMetre();
  g.alpha = s.aperture / (2 * kW0);
  g.probe_size = 0.5 / s.pxPerMetre();
  auto spread = [&](double dz) {
    sem.setWorkingDistance(kW0 + dz);
    cv::Mat img;
    sem.renderNoiseFree(cMsFor({}), &img);
    const float* row = img.ptr<float>(32);
    double sum = 0, m1 = 0, m2 = 0;
    for (int u = 1; u < 256; ++u) {
      const double w = row[u] - row[u - 1], x = u - 0.5;
      sum += w, m1 += w * x, m2 += w * x * x;
    }
    m1 /= sum;
    return m2 / sum - m1 * m1;
  };
  const double base = spread(0) - std::pow(g.sigmaPixels(0), 2);
  for (double k : {1.0, 2.0, 5.0, 10.0}) {
    g.alpha = s.aperture / (2 * (kW0 + k * dof));
    const double exp2 = std::pow(g.sigmaPixels(k * dof), 2);
    const double measured = spread(k * dof) - base;
    std::printf("dz = %4.1f DOF: edge variance %.3f px^2, beam %.3f px^2\n", k, measured, exp2);
    EXPECT_NEAR(measured, exp2, 0.05 * exp2 + 0.05) << "dz = " << k << " DOF";
  }
  // At DOF / 2 the beam is about one pixel across (FWHM).
  g.alpha = s.aperture / (2 * kW0);
  EXPECT_NEAR(g.sigmaPixels(dof / 2) * 2.35482,
              std::hypot(0.5, s.screen_pixel * s.pxPerMetre() / s.magnification), 1e-5);
}

TEST(SimulatedSem, TiltedSampleIsSharpInTheBandAtTheFocusPlane) {
  SemSettings s = quietSettings();
  s.aperture = 120e-6;  // DOF 8.3 um: a 30 deg tilt then spans about +-4 DOF over the field
  // Tilt about y_F: depth varies along the image columns. Then raise the stage so that the sample
  // crosses the focus plane at column u_f.
  const double ry = 30, u_f = 700;
  // A stationary fine-grained texture (smoothed white noise), so that every strip has the same spectrum and
  // the ratio below depends on the blur alone (gold's few large particles per strip would not).
  cv::Mat noise(2048, 2048, CV_32F);
  cv::randn(noise, 0.5, 0.15);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 1.0);
  const auto tex = makeRasterTexture(noise, 60e-9);
  SimulatedSem probe(s, tex, std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  const double xf = (u_f - probe.u0()) / s.pxPerMetre();
  // With R = Ry(ry), the surface point at platform x has cZ = W0 + x sin(ry) (z_c = -z_F) and
  // cX = x cos(ry): put the crossing at cX = xf by moving the stage in z by xf tan(ry).
  const double z = xf * std::tan(deg2rad(ry));
  const vpHomogeneousMatrix cMs = cMsFor({0, 0, z, 0, ry, 0});
  double zc;
  ASSERT_TRUE(PlaneRenderer::depthAt(RenderGeometry{}, cMs, u_f, 383.5, &zc));
  EXPECT_NEAR(zc, kW0, 1e-9);
  SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), fixed(cMs));
  SemSettings sharp = s;
  sharp.aperture = 1e-9;  // no defocus anywhere: the reference for the texture's own contrast per strip
  SimulatedSem ref(sharp, tex, std::make_shared<SimulatedClock>(), fixed(cMs));
  cv::Mat img, img_ref;
  sem.renderNoiseFree(cMs, &img);
  ref.renderNoiseFree(cMs, &img_ref);
  const int strip = 32;
  std::vector<double> ratio;
  // Columns 64 .. 960 see the texture (it is 123 um wide, 106 um across once foreshortened).
  const int first = 64;
  for (int u = first; u + strip <= 960; u += strip) {
    const cv::Rect r(u, 0, strip, 768);
    ratio.push_back(gradientEnergy(img, r) / gradientEnergy(img_ref, r));
  }
  const size_t best = std::max_element(ratio.begin(), ratio.end()) - ratio.begin();
  const double y0 = ratio[best - 1], y1 = ratio[best], y2 = ratio[best + 1];
  const double peak_u = first + (best + 0.5) * strip + 0.5 * strip * (y0 - y2) / (y0 - 2 * y1 + y2) - 0.5;
  std::printf(
      "tilted 30 deg: sharpest at column %.1f (focus plane crosses at %.0f); ratio %.2f there, %.3f at "
      "u=64\n",
      peak_u, u_f, y1, ratio.front());
  EXPECT_NEAR(peak_u, u_f, strip / 2.0);
  for (size_t i = best; i + 1 < ratio.size(); ++i) EXPECT_LT(ratio[i + 1], ratio[i]) << "strip " << i + 1;
  for (size_t i = best; i > 0; --i) EXPECT_LT(ratio[i - 1], ratio[i]) << "strip " << i - 1;
  EXPECT_LT(ratio.front(), 0.1 * y1);  // 4 DOF away is much blurred

  // The far side really is defocused by several DOF (the check spans the blur ladder, not one level).
  const double dof = sem.depthOfField();
  double z64;
  ASSERT_TRUE(PlaneRenderer::depthAt(RenderGeometry{}, cMs, first, 383.5, &z64));
  EXPECT_GT(std::abs(kW0 - z64) / dof, 3.0);
}

// ---------------------------------------------------------------------------------------------------
// A tilted plane is blended from a ladder of uniform renders, each rendered over the rectangle of pixels
// whose blur is near its rung. A pixel of the extreme blur that falls outside its rung's rectangle (a
// rounding at the rectangle's edge) would be blended from memory the renderer did not write this frame: what
// it drew before would then show. So a renderer that first drew something else must give the same frame as a
// fresh one.
TEST(SimulatedSem, TiltedRenderDoesNotDependOnWhatTheRendererDrewBefore) {
  SemSettings s = quietSettings();
  s.aperture = 120e-6;  // DOF 8.3 um: small tilts already need a ladder of several rungs
  int compared = 0;
  for (const double ry : {0.3, 0.5, 1.5, 8.0})
    for (const double rx : {0.0, 4.0}) {
      const vpHomogeneousMatrix cMs = cMsFor({0, 0, 5e-6, rx, ry, 0});
      SimulatedSem fresh(s, goldTexture(), std::make_shared<SimulatedClock>(), fixed(cMs));
      SimulatedSem used(s, goldTexture(), std::make_shared<SimulatedClock>(), fixed(cMs));
      cv::Mat before, expected, got;
      // Another tilt, about the other axis and out of focus: its rungs cover other pixels with other values.
      used.renderNoiseFree(cMsFor({0, 0, -10e-6, ry + 2, rx + 2, 0}), &before);
      fresh.renderNoiseFree(cMs, &expected);
      used.renderNoiseFree(cMs, &got);
      EXPECT_EQ(cv::norm(expected, got, cv::NORM_INF), 0.0) << "rx " << rx << " deg, ry " << ry << " deg";
      ++compared;
    }
  EXPECT_EQ(compared, 8);
}

TEST(SimulatedSem, AMovingSampleShearsTheImageBandByBand) {
  SemSettings s = quietSettings();
  s.scan_speed = 1;  // 57 ms
  s.scan_bands = 16;
  const double T = scanCycleTime(1);
  const double shift_px = 24;                      // over one frame
  const double v = shift_px / s.pxPerMetre() / T;  // m/s along x_c
  auto clock = std::make_shared<SimulatedClock>(2.0);
  const double t0 = clock->now();
  const vpHomogeneousMatrix base = cMsFor({});
  SimulatedSem sem(s, goldTexture(), clock, [&](double t) {
    vpHomogeneousMatrix M = base;
    M[0][3] += v * (t - t0);
    return M;
  });
  Frame f;
  ASSERT_TRUE(sem.acquire(&f));
  cv::Mat frame, still;
  asMat(f.image).convertTo(frame, CV_32F);
  sem.renderNoiseFree(base, &still);
  const int H = 768, B = 16;
  std::vector<double> shifts;
  for (int b = 0; b < B; ++b) {
    const cv::Rect r(0, b * H / B, 1024, H / B);
    // Each band is the still sample at that band's mid-scan pose (8-bit rounding aside) ...
    const double t = t0 + (b + 0.5) * T / B;
    vpHomogeneousMatrix M = base;
    M[0][3] += v * (t - t0);
    cv::Mat at_t, next;
    sem.renderNoiseFree(M, &at_t);
    M[0][3] += v * T / B;
    sem.renderNoiseFree(M, &next);
    const double same = cv::norm(frame(r), at_t(r), cv::NORM_L1) / r.area();
    const double other = cv::norm(frame(r), next(r), cv::NORM_L1) / r.area();
    EXPECT_LT(same, 0.3) << "band " << b;
    EXPECT_GT(other, 10 * same + 1) << "band " << b;
    // ... so the image is sheared: the bands shift by v t px.
    const cv::Rect rc(64, b * H / B, 896, H / B);
    const cv::Point2d d = cv::phaseCorrelate(still(rc), frame(rc));
    const double expected = v * ((b + 0.5) * T / B) * s.pxPerMetre();
    EXPECT_NEAR(d.x, expected, 0.2) << "band " << b;  // phaseCorrelate's sub-pixel estimate is biased ~0.1 px
    EXPECT_NEAR(d.y, 0.0, 0.2) << "band " << b;
    shifts.push_back(d.x);
  }
  std::printf("moving sample: band shifts %.2f .. %.2f px, top-to-bottom %.2f px (expected %.2f)\n",
              shifts.front(), shifts.back(), shifts.back() - shifts.front(), shift_px * (B - 1) / B);
  EXPECT_NEAR(shifts.back() - shifts.front(), shift_px * (B - 1) / B, 0.3);
}

TEST(SimulatedSem, DriftMovesTheImageSlowlyInAFixedDirection) {
  SemSettings s = quietSettings();
  s.width = 512;
  s.height = 384;
  s.drift_speed =
      1e-7;  // 100 nm/s (fast, so that phaseCorrelate's ~0.1 px bias does not matter): 9 px in 10 s
  auto clock = std::make_shared<SimulatedClock>();
  SimulatedSem sem(s, goldTexture(), clock, fixed(cMsFor({})));
  Frame a, b, c;
  sem.acquire(&a);
  clock->sleepFor(10.0);
  sem.acquire(&b);
  clock->sleepFor(10.0);
  sem.acquire(&c);
  cv::Mat fa, fb, fc;
  asMat(a.image).convertTo(fa, CV_32F);
  asMat(b.image).convertTo(fb, CV_32F);
  asMat(c.image).convertTo(fc, CV_32F);
  const cv::Point2d d1 = cv::phaseCorrelate(fa, fb), d2 = cv::phaseCorrelate(fa, fc);
  const double expected = s.drift_speed * (b.timestamp - a.timestamp) * s.pxPerMetre();
  std::printf("drift: %.3f px in %.1f s (expected %.3f), then %.3f px\n", std::hypot(d1.x, d1.y),
              b.timestamp - a.timestamp, expected, std::hypot(d2.x, d2.y));
  EXPECT_NEAR(std::hypot(d1.x, d1.y), expected, 0.15);
  EXPECT_NEAR(std::hypot(d2.x, d2.y), 2 * expected, 0.2);
  // The pose the renderer images is reported: c rendered noise-free at imagedSamplePose(mid-scan) matches.
  const double t_mid = 0.5 * (c.scan_start + c.timestamp);
  cv::Mat expect_c, undrifted;
  sem.renderNoiseFree(sem.imagedSamplePose(t_mid), &expect_c);
  sem.renderNoiseFree(cMsFor({}), &undrifted);
  // (Within the frame the drift still moves 0.05 px from first to last band.)
  EXPECT_LT(cv::norm(fc, expect_c, cv::NORM_L1), 0.05 * cv::norm(fc, undrifted, cv::NORM_L1));
  // Same direction both times.
  EXPECT_GT((d1.x * d2.x + d1.y * d2.y) / (std::hypot(d1.x, d1.y) * std::hypot(d2.x, d2.y)), 0.999);
}

TEST(SimulatedSem, BrightnessAndContrastFollowTheWorkingDistance) {
  SemSettings s = quietSettings();
  s.width = 64;
  s.height = 64;
  s.brightness_per_wd = 20;  // +2 % per mm
  s.contrast_per_wd = -50;   // -5 % per mm
  cv::Mat two(2, 2, CV_32F, cv::Scalar(0.25));
  two.at<float>(0, 1) = two.at<float>(1, 0) = 0.75;
  const double grey = 191 / 255.0;  // exact in 8 bits, as the renderer keeps the texture near focus
  SimulatedSem sem(s, flatTexture(grey), std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  cv::Mat img;
  sem.renderNoiseFree(cMsFor({}), &img);
  EXPECT_NEAR(img.at<float>(32, 32), grey * 255, 1e-3);
  ASSERT_TRUE(sem.setWorkingDistance(kW0 + 1e-3));
  sem.renderNoiseFree(cMsFor({0, 0, -1e-3, 0, 0, 0}), &img);  // sample followed: in focus again
  EXPECT_NEAR(img.at<float>(32, 32), 127.5 * 1.02 + 255 * 0.95 * (grey - 0.5), 1e-3);
}

// ---------------------------------------------------------------------------------------------------
TEST(SimulatedSem, LimitsAreCheckedAndSettingsUnchangedWhenRefused) {
  SimulatedSem sem(quietSettings(), flatTexture(0.5), std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  Status st = sem.setWorkingDistance(0.2);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("working distance"), std::string::npos) << st.message();
  EXPECT_DOUBLE_EQ(sem.workingDistance(), kW0);
  EXPECT_EQ(sem.setMagnification(-5).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(sem.setMagnification(std::nan("")).code(), StatusCode::kInvalidArgument);
  EXPECT_DOUBLE_EQ(sem.magnification(), 1000);
  EXPECT_EQ(sem.setScanSpeed(9).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(sem.scanSpeed(), 2);
  ASSERT_TRUE(sem.setMagnification(2000));
  EXPECT_NEAR(sem.pixelSizeX(), 1 / (8970.0 * 2000), 1e-18);
  EXPECT_NEAR(sem.depthOfField(), 2 * 1e-4 * 5e-3 / (30e-6 * 2000), 1e-15);
  SemSettings bad = quietSettings();
  bad.magnification = 0;
  EXPECT_THROW(SimulatedSem(bad, flatTexture(0.5), std::make_shared<SimulatedClock>(), fixed(cMsFor({}))),
               Error);
}

TEST(SimulatedSem, InjectedFaultsGiveTheirDocumentedErrors) {
  auto clock = std::make_shared<SimulatedClock>();
  SemSettings s = quietSettings();
  s.width = 128;
  s.height = 96;
  SimulatedSem sem(s, flatTexture(0.5), clock, fixed(cMsFor({})));
  Frame f;
  sem.injectFault(SemFault::kFrameTimeout, 1);
  double t = clock->now();
  Status st = sem.acquire(&f);
  EXPECT_EQ(st.code(), StatusCode::kTimeout);
  EXPECT_NEAR(clock->now() - t, sem.frameTime() + sem.limits().frame_timeout, 1e-9);
  EXPECT_TRUE(sem.acquire(&f));  // the fault has been used up
  EXPECT_EQ(f.index, 0u);

  sem.injectFault(SemFault::kSetRefused, 2);
  EXPECT_EQ(sem.setWorkingDistance(6e-3).code(), StatusCode::kCommunicationFailed);
  EXPECT_EQ(sem.setScanSpeed(3).code(), StatusCode::kCommunicationFailed);
  EXPECT_DOUBLE_EQ(sem.workingDistance(), kW0);
  EXPECT_EQ(sem.scanSpeed(), 2);
  EXPECT_TRUE(sem.setScanSpeed(3));

  sem.injectFault(SemFault::kBlankFrame, 1);
  t = clock->now();
  ASSERT_TRUE(sem.acquire(&f));
  EXPECT_NEAR(clock->now() - t, sem.frameTime(), 1e-9);
  double lo, hi;
  cv::minMaxLoc(asMat(f.image), &lo, &hi);
  EXPECT_EQ(hi, 0.0);
  sem.injectFault(SemFault::kSaturatedFrame, 1);
  ASSERT_TRUE(sem.acquire(&f));
  cv::minMaxLoc(asMat(f.image), &lo, &hi);
  EXPECT_EQ(lo, 255.0);
  ASSERT_TRUE(sem.acquire(&f));
  cv::minMaxLoc(asMat(f.image), &lo, &hi);
  EXPECT_NEAR(lo, 128, 1);
  EXPECT_NEAR(hi, 128, 1);
  EXPECT_EQ(f.index, 3u);
  EXPECT_EQ(f.working_distance, kW0);
  EXPECT_NEAR(f.pixel_size, 1 / 8.97e6, 1e-18);
}

// A texture of one's own, without raster levels: the simulator rasterizes it.
class Grating : public SampleTexture {
 public:
  double sample(double sx, double, double) const override {
    return 0.5 + 0.4 * std::sin(2 * kPi * sx / 10e-6);
  }
  double width() const override { return 200e-6; }
  double height() const override { return 200e-6; }
  double background() const override { return 0.5; }
};

TEST(SimulatedSem, AnalyticTextureWithoutPyramidIsRasterized) {
  SemSettings s = quietSettings();
  s.width = 256;
  s.height = 64;
  SimulatedSem sem(s, std::make_shared<Grating>(), std::make_shared<SimulatedClock>(), fixed(cMsFor({})));
  cv::Mat img;
  sem.renderNoiseFree(cMsFor({}), &img);
  // A 10 um period is 90 px: blur and rasterization change it by far less than a grey level (the 0.5 is
  // the 8-bit rounding of the texture near focus).
  for (int u = 0; u < 256; u += 17) {
    const double sx = (u - sem.u0()) / s.pxPerMetre();
    EXPECT_NEAR(img.at<float>(32, u), 255 * (0.5 + 0.4 * std::sin(2 * kPi * sx / 10e-6)), 0.6) << u;
  }
}

TEST(SimulatedSem, FocusGroundTruthFollowsTheSample) {
  auto clock = std::make_shared<SimulatedClock>();
  SemSettings s = quietSettings();
  const vpHomogeneousMatrix M = cMsFor({3e-6, -2e-6, 12e-6, 3, -2, 10});
  SimulatedSem sem(s, flatTexture(0.5), clock, fixed(M));
  // Plane through o with normal n: the axis point has n . (0, 0, z) = n . o.
  const double nz = M[2][2], no = M[0][2] * M[0][3] + M[1][2] * M[1][3] + M[2][2] * M[2][3];
  EXPECT_NEAR(sem.sampleFocusDistance(0), no / nz, 1e-12);
  EXPECT_NEAR(sem.focusError(0), kW0 - no / nz, 1e-12);
}

}  // namespace
}  // namespace semvs
