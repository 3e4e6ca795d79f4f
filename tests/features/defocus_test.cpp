// The defocus model: dG/dsigma from the heat equation against central differences of G on Gaussian-blurred
// images, G against sharpness.hpp's gradientEnergy, the beam model, and the wobble focus estimate's sign and
// scale.
#include "semvs/features/defocus.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/features/depth_feature.hpp"
#include "semvs/features/sharpness.hpp"

#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

namespace semvs {
namespace {

cv::Mat sharpTexture(int w, int h, unsigned seed) {
  // White noise, lightly blurred (sigma 0.6 px), with a low-frequency component: energy up to Nyquist.
  cv::RNG rng(seed);
  cv::Mat n(h, w, CV_32F), lo(h, w, CV_32F);
  rng.fill(n, cv::RNG::NORMAL, 0, 40);
  rng.fill(lo, cv::RNG::NORMAL, 0, 400);
  cv::GaussianBlur(n, n, cv::Size(0, 0), 0.6);
  cv::GaussianBlur(lo, lo, cv::Size(0, 0), 8);
  return n + lo + 128;
}

cv::Mat blur(const cv::Mat& img, double sigma) {
  cv::Mat out;
  const int k = 2 * static_cast<int>(std::ceil(5 * sigma)) + 1;
  cv::GaussianBlur(img, out, cv::Size(k, k), sigma, sigma, cv::BORDER_REFLECT);
  return out;
}

TEST(Defocus, GradientEnergyMatchesSharpnessModule) {
  const cv::Mat img = blur(sharpTexture(300, 200, 1), 1.0);
  const DefocusMeasures m = measureDefocus(img, cv::Rect(), 3);
  EXPECT_NEAR(m.gradient_energy, gradientEnergy(img(cv::Rect(2, 2, 296, 196))), 1e-9 * m.gradient_energy);
}

TEST(Defocus, SigmaDerivativeMatchesNumericDerivativeOnBlurredImages) {
  // I(sigma) = I0 (*) g(sigma): dG/dsigma from the image at sigma alone vs (G(sigma+h) - G(sigma-h)) / 2h.
  const cv::Mat sharp = sharpTexture(400, 300, 2);
  for (double sigma : {1.0, 1.5, 2.5, 4.0}) {
    const double h = 0.02;
    const cv::Mat I = blur(sharp, sigma);
    const DefocusMeasures m = measureDefocus(I, cv::Rect(), 20);
    const double Gp = measureDefocus(blur(sharp, sigma + h), cv::Rect(), 20).gradient_energy;
    const double Gm = measureDefocus(blur(sharp, sigma - h), cv::Rect(), 20).gradient_energy;
    const double numeric = (Gp - Gm) / (2 * h);
    SCOPED_TRACE(sigma);
    EXPECT_LT(numeric, 0);
    // Discretization (the sampled kernel, the finite-difference Laplacian) costs 2.5 % at sigma 1 (total
    // blur 1.17 px with the texture's own), under 1 % from 1.5 px.
    EXPECT_NEAR(m.dG_dsigma(sigma), numeric, (sigma < 1.2 ? 0.03 : 0.01) * std::abs(numeric));
  }
}

TEST(Defocus, BeamModel) {
  SemSettings sem;  // 1000x, WD 5 mm, A 30 um
  const BeamModel b = beamModelFromSettings(sem);
  EXPECT_NEAR(b.alpha, 3e-3, 1e-12);
  EXPECT_NEAR(b.probe_size, 0.5 / sem.pxPerMetre(), 1e-15);
  // DOF = (delta / M) / alpha: at f = +-DOF/2 the cone's diameter 2 alpha |f| is one screen pixel.
  const double dof = sem.depthOfField();
  EXPECT_NEAR(2 * b.alpha * dof / 2, sem.screen_pixel / sem.magnification, 1e-12);
  EXPECT_NEAR(b.sigmaPixels(0), 0.5 / kFwhmToSigma, 1e-12);
  EXPECT_EQ(b.sigmaPixels(20e-6), b.sigmaPixels(-20e-6));
  const double f = 15e-6, h = 1e-9;
  EXPECT_NEAR(b.dSigmaDf(f), (b.sigmaPixels(f + h) - b.sigmaPixels(f - h)) / (2 * h), 1e-6 * b.dSigmaDf(f));
  EXPECT_LT(b.dSigmaDf(-f), 0);
  const double d = 8e-6;
  const auto s2 = [&](double x) { return b.sigmaPixels(x) * b.sigmaPixels(x); };
  EXPECT_NEAR(s2(f + d) - s2(f - d), b.wobbleVarianceSlope(d) * f, 1e-9 * s2(f + d));
  BeamModel bad = b;
  bad.alpha = 0;
  EXPECT_THROW(bad.validate(), Error);
}

TEST(Defocus, WobbleGivesTheSignedFocusError) {
  // Frames at W + d and W - d of a scene at focus error f, blurred by the beam model, plus a common
  // smoothing: the estimate has f's sign and about its size on both sides of focus, and 0 at focus.
  SemSettings sem;
  const BeamModel b = beamModelFromSettings(sem);
  const cv::Mat sharp = sharpTexture(400, 300, 3);
  const double d = 8e-6, smooth = 1.0;
  for (double f : {-40e-6, -12e-6, -3e-6, 0.0, 3e-6, 12e-6, 40e-6}) {
    auto frame = [&](double ff) {
      const double s = std::sqrt(b.sigmaPixels(ff) * b.sigmaPixels(ff) + smooth * smooth);
      return blur(sharp, s);
    };
    const DefocusMeasures p = measureDefocus(frame(f + d), cv::Rect(), 20);
    const DefocusMeasures m = measureDefocus(frame(f - d), cv::Rect(), 20);
    const double est = focusErrorFromWobble(p, m, b, d);
    SCOPED_TRACE(f);
    ASSERT_TRUE(std::isfinite(est));
    if (f == 0) {
      EXPECT_NEAR(est, 0, 0.05e-6);
    } else {
      EXPECT_GT(est * f, 0);                             // the side of focus
      EXPECT_NEAR(est, f, 0.15 * std::abs(f) + 0.2e-6);  // and the distance (first order in the variance)
    }
  }
  const cv::Mat blank(100, 100, CV_32F, cv::Scalar(10));
  EXPECT_TRUE(std::isnan(focusErrorFromWobble(measureDefocus(blank), measureDefocus(blank), b, d)));
}

// The block mean of binImage, against the plain definition (a zeroed sum of each block's rows' sums, then
// scaled: the summation order binImage keeps) bit for bit, on 8-bit and float frames, factors 1 and 4 to
// 32 (8-bit frames: integer sums, and factor 4 its own AVX2 pass); factor 2 within float rounding.
TEST(Defocus, BinImageIsTheBlockMeanBitForBitAtEveryLevel) {
  const cv::Mat f = blur(sharpTexture(203, 150, 4), 0.8);
  cv::Mat u8;
  f.convertTo(u8, CV_8U);
  for (const cv::Mat& img : {f, u8}) {
    for (int level = 0; level <= 5; ++level) {
      const int k = 1 << level, W = img.cols / k, H = img.rows / k;
      cv::Mat ref(H, W, CV_32F, cv::Scalar(0)), b;
      for (int i = 0; i < H; ++i)
        for (int a = 0; a < k; ++a)
          for (int j = 0; j < W; ++j) {
            float acc = 0;
            for (int c = 0; c < k; ++c)
              acc += img.depth() == CV_8U ? static_cast<float>(img.at<unsigned char>(i * k + a, j * k + c))
                                          : img.at<float>(i * k + a, j * k + c);
            ref.at<float>(i, j) += acc;
          }
      ref *= 1.0f / static_cast<float>(k * k);
      binImage(img, level, &b);
      ASSERT_EQ(b.size(), ref.size());
      // Factor 2 has its own vectorizable sum (the four pixels in one expression): float rounding apart.
      const double bound = k == 2 ? 1e-4 : 0.0;
      EXPECT_LE(cv::norm(b, ref, cv::NORM_INF), bound) << "level " << level << " depth " << img.depth();
    }
  }
}

// An 8-bit frame's G is summed in integers: exactly the mean of the squared central differences (against
// a double-precision sum), on widths that leave every remainder of the 16-pixel steps; its float copy's G
// (single-precision rows) agrees to float rounding.
TEST(Defocus, EightBitGradientEnergyIsExactAndItsFloatCopysWithinFloatRounding) {
  for (int w : {40, 203, 1024, 1031}) {
    cv::Mat f = blur(sharpTexture(w, 37, 7), 0.7), u8;
    f.convertTo(u8, CV_8U);
    double exact = 0;
    for (int i = 3; i < u8.rows - 3; ++i)
      for (int j = 3; j < u8.cols - 3; ++j) {
        const double ax = 0.5 * (u8.at<unsigned char>(i, j + 1) - u8.at<unsigned char>(i, j - 1));
        const double ay = 0.5 * (u8.at<unsigned char>(i + 1, j) - u8.at<unsigned char>(i - 1, j));
        exact += ax * ax + ay * ay;
      }
    exact /= static_cast<double>((u8.rows - 6) * (u8.cols - 6));
    EXPECT_EQ(measureDefocus(u8, cv::Rect(), 3, false).gradient_energy, exact) << w;
    cv::Mat copy;
    u8.convertTo(copy, CV_32F);
    EXPECT_NEAR(measureDefocus(copy, cv::Rect(), 3, false).gradient_energy, exact, 1e-6 * exact) << w;
  }
}

// WobbleMeter on an 8-bit frame measures it at level 0 directly and bins the far level in one pass: the
// same sample as the two-step path on the frame's float copy (G to float rounding, the far level's G and
// slope bit for bit, its block means being exact), at levels 0 and 1.
TEST(Defocus, WobbleMeterOnAnEightBitFrameMeasuresWhatItsFloatCopyGives) {
  cv::Mat u8;
  blur(sharpTexture(517, 389, 8), 0.9).convertTo(u8, CV_8U);
  cv::Mat copy;
  u8.convertTo(copy, CV_32F);
  for (int level : {0, 1}) {
    WobbleMeter a(level, 2, 1.0), b(level, 2, 1.0);
    const WobbleSample s8 = a.measure(u8), s32 = b.measure(copy);
    EXPECT_NEAR(s8.G, s32.G, 1e-6 * s32.G) << level;
    EXPECT_EQ(s8.G_far, s32.G_far) << level;
    EXPECT_EQ(s8.dG_dvariance_far, s32.dG_dvariance_far) << level;
  }
}

// separableSmooth sums each pixel's taps in tap order (rows, then columns, borders reflected without the edge
// pixel repeated twice: OpenCV's BORDER_REFLECT): the AVX2 passes and the generic ones give that sum bit for
// bit, at widths below, at and above their 8- and 32-pixel steps and with kernels wider than their 64 taps.
TEST(Defocus, SeparableSmoothIsTheTapOrderSumBitForBit) {
  auto reflect = [](int i, int n) {
    while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
    return i;
  };
  for (int taps : {3, 9, 13, 67}) {
    std::vector<float> k(static_cast<std::size_t>(taps));
    for (int i = 0; i < taps; ++i)
      k[static_cast<std::size_t>(i)] = 1.0f / static_cast<float>(taps) + 1e-3f * i;
    const int r = taps / 2;
    for (int w : {7, 40, 203}) {
      const cv::Mat img = blur(sharpTexture(w, 37, 9), 0.8);
      cv::Mat rows(img.size(), CV_32F), ref(img.size(), CV_32F), tmp, out;
      for (int y = 0; y < img.rows; ++y)
        for (int x = 0; x < img.cols; ++x) {
          float a = 0;
          for (int i = -r; i <= r; ++i)
            a += k[static_cast<std::size_t>(i + r)] * img.at<float>(y, reflect(x + i, w));
          rows.at<float>(y, x) = a;
        }
      for (int y = 0; y < img.rows; ++y)
        for (int x = 0; x < img.cols; ++x) {
          float a = 0;
          for (int i = -r; i <= r; ++i)
            a += k[static_cast<std::size_t>(i + r)] * rows.at<float>(reflect(y + i, img.rows), x);
          ref.at<float>(y, x) = a;
        }
      separableSmooth(img, k.data(), taps, &tmp, &out);
      EXPECT_EQ(cv::norm(out, ref, cv::NORM_INF), 0.0) << taps << " taps, width " << w;
    }
  }
}

// A symmetric kernel (every Gaussian's) is summed in pairs, k[r] p[x] + sum_i k[r - i] (p[x - i] + p[x + i]),
// rows then columns, borders reflected: the AVX2 passes and the generic ones give that sum bit for bit, and
// it is the tap-order sum within float rounding. Widths and kernels as above (67 taps: the generic passes).
TEST(Defocus, SeparableSmoothOfASymmetricKernelIsThePairedSumBitForBit) {
  auto reflect = [](int i, int n) {
    while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
    return i;
  };
  for (int taps : {3, 9, 13, 67}) {
    const cv::Mat g = cv::getGaussianKernel(taps, 0.2 * taps, CV_32F);
    const std::vector<float> k(g.ptr<float>(), g.ptr<float>() + taps);
    const int r = taps / 2;
    for (int w : {7, 40, 203}) {
      const cv::Mat img = blur(sharpTexture(w, 37, 9), 0.8);
      cv::Mat rows(img.size(), CV_32F), paired(img.size(), CV_32F), tap_order, tmp, out;
      auto pairedSum = [&](auto at, int x, int n) {
        float a = k[static_cast<std::size_t>(r)] * at(x);
        for (int i = 1; i <= r; ++i)
          a += k[static_cast<std::size_t>(r - i)] * (at(reflect(x - i, n)) + at(reflect(x + i, n)));
        return a;
      };
      for (int y = 0; y < img.rows; ++y)
        for (int x = 0; x < img.cols; ++x)
          rows.at<float>(y, x) = pairedSum([&](int c) { return img.at<float>(y, c); }, x, w);
      for (int y = 0; y < img.rows; ++y)
        for (int x = 0; x < img.cols; ++x)
          paired.at<float>(y, x) = pairedSum([&](int c) { return rows.at<float>(c, x); }, y, img.rows);
      cv::sepFilter2D(img, tap_order, CV_32F, g, g, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
      separableSmooth(img, k.data(), taps, &tmp, &out);
      EXPECT_EQ(cv::norm(out, paired, cv::NORM_INF), 0.0) << taps << " taps, width " << w;
      EXPECT_LT(cv::norm(out, tap_order, cv::NORM_INF), 1e-3) << taps << " taps, width " << w;
    }
  }
}

// An 8-bit image is smoothed as its float conversion, bit for bit (its row pass widens the bytes as it reads
// them, in the AVX2 and the generic passes), at the same widths and kernels.
TEST(Defocus, SeparableSmoothOfBytesIsTheSmoothingOfTheirFloatConversionBitForBit) {
  for (int taps : {3, 9, 13, 67, -9}) {  // -9: a symmetric kernel of 9 taps
    const bool symmetric = taps < 0;
    taps = std::abs(taps);
    std::vector<float> k(static_cast<std::size_t>(taps));
    for (int i = 0; i < taps; ++i)
      k[static_cast<std::size_t>(i)] =
          1.0f / static_cast<float>(taps) + 1e-3f * (symmetric ? std::abs(i - taps / 2) : i);
    for (int w : {7, 40, 203}) {
      cv::Mat bytes, as_float, tmp, out, ref;
      blur(sharpTexture(w, 37, 9), 0.8).convertTo(bytes, CV_8U);
      bytes.convertTo(as_float, CV_32F);
      separableSmooth(as_float, k.data(), taps, &tmp, &ref);
      separableSmooth(bytes, k.data(), taps, &tmp, &out);
      ASSERT_EQ(out.type(), CV_32FC1);
      EXPECT_GT(cv::norm(ref, cv::NORM_INF), 10.0);  // the image is not blank
      EXPECT_EQ(cv::norm(out, ref, cv::NORM_INF), 0.0) << taps << " taps, width " << w;
    }
  }
}

// One buffer given as both the row pass's rows and the output would be overwritten while it is read: refused.
TEST(Defocus, SeparableSmoothRefusesOneBufferAsBothIntermediateAndOutput) {
  const cv::Mat img = blur(sharpTexture(40, 30, 3), 0.8);
  const float k[3] = {0.25f, 0.5f, 0.25f};
  cv::Mat buffer;
  try {
    separableSmooth(img, k, 3, &buffer, &buffer);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("two buffers"), std::string::npos) << e.what();
  }
}

TEST(Defocus, SmoothingAndBinningHelpers) {
  const cv::Mat img = blur(sharpTexture(203, 150, 4), 0.8);
  cv::Mat tmp, out, ref;
  for (double sigma : {1.0, 1.7}) {
    gaussianSmooth(img, sigma, &tmp, &out);
    const int r = static_cast<int>(std::ceil(3 * sigma));
    cv::GaussianBlur(img, ref, cv::Size(2 * r + 1, 2 * r + 1), sigma, sigma, cv::BORDER_REFLECT);
    EXPECT_LT(cv::norm(out, ref, cv::NORM_INF), 1e-3) << sigma;  // grey levels ~128: 1e-5 relative
  }
  cv::Mat b;
  binImage(img, 1, &b);
  ASSERT_EQ(b.cols, 101);
  ASSERT_EQ(b.rows, 75);
  EXPECT_NEAR(
      b.at<float>(10, 20),
      0.25 * (img.at<float>(20, 40) + img.at<float>(20, 41) + img.at<float>(21, 40) + img.at<float>(21, 41)),
      1e-4);
  binImage(img, 2, &b);
  double m = 0;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) m += img.at<float>(8 + i, 12 + j) / 16;
  EXPECT_NEAR(b.at<float>(2, 3), m, 1e-4);
  EXPECT_THROW(binImage(img, 1, nullptr), Error);
  // The fast G-only path agrees with the full one.
  EXPECT_NEAR(measureDefocus(img, cv::Rect(), 3, false).gradient_energy, measureDefocus(img).gradient_energy,
              1e-6 * measureDefocus(img).gradient_energy);
}

TEST(Defocus, WobbleMeterFarEstimateIsMonotonic) {
  // The far estimate (binned, smoothed, each pair's own slope) keeps f's sign and grows with |f| out to
  // the 100 um a start can reach, where the fine estimate with a fixed slope would saturate.
  SemSettings sem;
  const BeamModel b = beamModelFromSettings(sem);
  const cv::Mat sharp = sharpTexture(512, 384, 5);
  WobbleMeter meter(1, 2, 1.0);
  BeamModel far = b;
  far.pixel_size = 4 * b.pixel_size;
  const double d = 8e-6;
  double previous = -1e9;
  for (double f : {-100e-6, -60e-6, -30e-6, -10e-6, 0.0, 10e-6, 30e-6, 60e-6, 100e-6}) {
    auto frame = [&](double ff) { return blur(sharp, std::max(0.3, b.sigmaPixels(ff))); };
    const WobbleSample p = meter.measure(frame(f + d)), m = meter.measure(frame(f - d));
    const double est =
        focusErrorFromWobble(p.G_far, m.G_far, 0.5 * (p.dG_dvariance_far + m.dG_dvariance_far), far, d);
    SCOPED_TRACE(f);
    EXPECT_GT(est, previous);
    if (f != 0) {
      EXPECT_GT(est * f, 0);
    }
    EXPECT_NEAR(est, f, 0.25 * std::abs(f) + 1.5e-6);
    previous = est;
  }
}

// The depth feature's error e = f^ - f^* has J = e_z: a camera displacement d_z towards the sample raises
// the focus error f = W - cZ by d_z, so de/dd_z = 1 to first order (numeric derivative over frames blurred
// with the beam model); its equations are J^T J = e_z e_z^T, J^T e = e e_z, and its noise the RMS change of
// e between pairs.
TEST(DepthFeature, ErrorDerivativeIsTheUnitDepthRowAndTheEquationsCarryIt) {
  SemSettings sem;
  const BeamModel b = beamModelFromSettings(sem);
  const cv::Mat sharp = sharpTexture(512, 384, 6);
  const double d = 8e-6;
  // A common 0.5 px smoothing on top of the beam keeps every frame's blur above the texture's own (it does
  // not change sigma+^2 - sigma-^2, which is what the wobble measures).
  auto frame = [&](double f) { return blur(sharp, std::hypot(b.sigmaPixels(f), 0.5)); };
  // The feature is linear to first order about the desired depth (the desired pair's slope): in focus.
  const double f_star = 0;
  WobbleMeter meter(1, 2, 1.0);
  const cv::Mat dp = frame(f_star + d), dm = frame(f_star - d);
  DepthFeature feature(dp, dm, meter.measure(dp), meter.measure(dm), d, b, DepthFeatureOptions());
  // The error of a pair at focus error f (the frames at f + d, f - d), from a fresh state.
  auto error = [&](double f) {
    feature.reset();
    EXPECT_FALSE(feature.update(frame(f + d), +1));
    EXPECT_TRUE(feature.update(frame(f - d), -1));
    return feature.error();
  };
  const double h = 1e-6;
  const double numeric = (error(f_star + h) - error(f_star - h)) / (2 * h);
  // J's sign, and its scale to within the estimate's: the slope dG/dvar is the desired pair's, an average
  // over the wobble (+-8 um), while the derivative takes the local one; on this texture de/df reads 1.57
  // (the servo's depth gains are set on the simulated SEM, docs/servo.md).
  EXPECT_GT(numeric, 0.5);
  EXPECT_LT(numeric, 2.0);
  EXPECT_NEAR(error(f_star), 0, 0.05e-6);
  const double f = f_star + h, e = error(f);
  FeatureEquations eq;
  feature.equations(&eq);
  Eigen::Matrix<double, 6, 6> JtJ = Eigen::Matrix<double, 6, 6>::Zero();
  JtJ(2, 2) = 1;
  EXPECT_EQ(eq.JtJ, JtJ);
  EXPECT_EQ(eq.Jte(2), e);
  EXPECT_EQ(eq.Jte.norm(), std::abs(e));
  EXPECT_EQ(eq.squared_error, e * e);
  EXPECT_EQ(eq.count, 1);
  EXPECT_EQ(eq.noise, 0);  // one pair: no change measured yet
  // The next pair at another depth: the noise is then |the change of e| / sqrt(2).
  EXPECT_FALSE(feature.update(frame(f + 2e-6 - d), -1));  // same side as the last frame: no pair
  EXPECT_TRUE(feature.update(frame(f + 2e-6 + d), +1));
  feature.equations(&eq);
  EXPECT_GT(feature.error() - e, 1.5e-6);
  EXPECT_NEAR(eq.noise, (feature.error() - e) / std::sqrt(2.0), 1e-15);
}

}  // namespace
}  // namespace semvs
