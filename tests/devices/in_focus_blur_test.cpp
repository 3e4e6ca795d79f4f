// The simulated SEM's blur, measured in the Fourier domain against an independent reference: the model says
// that a pixel is texture (*) box(pixel) (*) Gaussian(sigma(dz)), sampled at the pixel centre
// (docs/simulated-sem.md). The reference is that model without the Gaussian, evaluated directly: each pixel
// the mean of the continuous texture (the bilinear interpolation of its texels, SampleTexture::sample at a
// point) over 12 x 12 points of the pixel's square. The render's transfer function against it,
// H(f) = sum Re(R conj(F)) / sum |F|^2 over rings of radial frequency f (R, F the Hann-windowed spectra of
// the noise-free render and of the reference), is fitted by exp(-2 pi^2 sigma^2 f^2) (least squares on
// ln H, f from 0.03 to 0.3 cycles per pixel, where the texture has power and H stays above 0.1 at 1 DOF).
// That sigma must be the beam's sigma(dz) from d0 and the aperture, in focus as well as out of it.
#include "semvs/devices/sim/simulated_sem.hpp"

#include "semvs/core/pose.hpp"
#include "semvs/features/defocus.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

constexpr double kW0 = 5e-3;
constexpr int kSize = 256;

vpHomogeneousMatrix frontal() {
  return vpHomogeneousMatrix(0, 0, kW0, kPi, 0, 0);
}

SemSettings quietSettings(double magnification) {
  SemSettings s;
  s.noise_scale = 0;
  s.drift_speed = 0;
  s.width = kSize;
  s.height = kSize;
  s.magnification = magnification;
  return s;
}

// The model without the beam: the continuous texture averaged over each pixel's square, grey 0..255.
cv::Mat referenceRender(const SampleTexture& tex, const SemSettings& s) {
  const double px = s.pxPerMetre(), c = (kSize - 1) / 2.0;
  constexpr int n = 12;
  cv::Mat ref(kSize, kSize, CV_32F);
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      double acc = 0;
      for (int b = 0; b < n; ++b)
        for (int a = 0; a < n; ++a) {
          // The frontal pose images sample point (sX, sY) at u = u0 + px sX, v = v0 - px sY.
          const double x = (u + (a + 0.5) / n - 0.5 - c) / px, y = -(v + (b + 0.5) / n - 0.5 - c) / px;
          acc += tex.sample(x, y, 0);
        }
      ref.at<float>(v, u) = static_cast<float>(255 * acc / (n * n));
    }
  return ref;
}

cv::Mat spectrum(const cv::Mat& image) {
  cv::Mat window, w, f;
  cv::createHanningWindow(window, image.size(), CV_32F);
  const cv::Scalar mean = cv::mean(image);
  cv::multiply(image - mean, window, w);
  cv::dft(w, f, cv::DFT_COMPLEX_OUTPUT);
  return f;
}

// Sigma (pixels) of the Gaussian transfer function from `reference` to `blurred`.
double fittedSigma(const cv::Mat& blurred, const cv::Mat& reference) {
  const cv::Mat R = spectrum(blurred), F = spectrum(reference);
  constexpr int kRings = 64;
  std::vector<double> cross(kRings, 0), power(kRings, 0);
  for (int y = 0; y < kSize; ++y)
    for (int x = 0; x < kSize; ++x) {
      const double fx = (x <= kSize / 2 ? x : x - kSize) / double(kSize);
      const double fy = (y <= kSize / 2 ? y : y - kSize) / double(kSize);
      const int ring = static_cast<int>(std::hypot(fx, fy) / 0.5 * kRings);
      if (ring >= kRings) continue;
      const cv::Vec2f r = R.at<cv::Vec2f>(y, x), f = F.at<cv::Vec2f>(y, x);
      cross[ring] += r[0] * f[0] + r[1] * f[1];
      power[ring] += f[0] * f[0] + f[1] * f[1];
    }
  double sf4 = 0, sf2l = 0;
  for (int k = 0; k < kRings; ++k) {
    const double f = (k + 0.5) / kRings * 0.5;
    if (f < 0.03 || f > 0.3) continue;
    const double h = cross[k] / power[k];
    if (!(h > 0)) continue;
    sf4 += f * f * f * f;
    sf2l += f * f * std::log(h);
  }
  return std::sqrt(std::max(0.0, -sf2l / sf4) / (2 * kPi * kPi));
}

struct BlurCase {
  double magnification;
  double focus_error_dof;
};

class InFocusBlur : public ::testing::TestWithParam<BlurCase> {};

TEST_P(InFocusBlur, FittedSigmaIsTheBeamModelsWithinFivePercent) {
  const BlurCase c = GetParam();
  const SemSettings s = quietSettings(c.magnification);
  auto tex = loadRasterTexture(test::dataPath("textures/gold.png"), 60e-9);
  SimulatedSem sem(s, tex, std::make_shared<SimulatedClock>(), [](double) { return frontal(); });
  const double dz = c.focus_error_dof * sem.depthOfField();
  ASSERT_TRUE(sem.setWorkingDistance(kW0 + dz).ok());
  BeamModel g;
  g.pixel_size = 1 / s.pxPerMetre();
  g.alpha = s.aperture / (2 * (kW0 + dz));
  g.probe_size = 0.5 / s.pxPerMetre();  // the default probe: half a pixel (FWHM)
  const double expected = g.sigmaPixels(dz);
  cv::Mat render;
  sem.renderNoiseFree(frontal(), &render);
  const double sigma = fittedSigma(render, referenceRender(*tex, s));
  std::printf("%gx, %g DOF: fitted sigma %.4f px, beam model %.4f px (ratio %.4f)\n", c.magnification,
              c.focus_error_dof, sigma, expected, sigma / expected);
  EXPECT_NEAR(sigma / expected, 1.0, 0.05);
}

// The default scene's 1000x (texels of 0.54 px), focus errors in DOF: in focus and within half a DOF the
// renderer takes the exact-box path, from 1 DOF the pyramid path.
INSTANTIATE_TEST_SUITE_P(GoldTexture, InFocusBlur,
                         ::testing::Values(BlurCase{1000, 0}, BlurCase{1000, 0.25}, BlurCase{1000, 0.5},
                                           BlurCase{1000, 1}, BlurCase{1000, 2}));

}  // namespace
}  // namespace semvs
