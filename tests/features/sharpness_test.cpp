// The sharpness measures of features/sharpness.hpp: each decreases as a texture is blurred, the normalized
// variance equals its definition, a region is measured on its own pixels, and misuse is refused.
#include "semvs/features/sharpness.hpp"
#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <random>

#include <cmath>

namespace semvs {
namespace {

const SharpnessMeasure kAll[] = {SharpnessMeasure::kGradientEnergy, SharpnessMeasure::kNormalizedVariance,
                                 SharpnessMeasure::kTenengrad,      SharpnessMeasure::kLaplacianEnergy,
                                 SharpnessMeasure::kBrenner,        SharpnessMeasure::kNormalizedTenengrad};

// A random texture with detail from one pixel to tens of pixels, mean about 128, 8-bit.
cv::Mat texture(int w = 320, int h = 240, uint64_t seed = 5) {
  cv::RNG rng(seed);
  cv::Mat acc(h, w, CV_32F, cv::Scalar(0));
  for (double s : {0.7, 2.0, 6.0}) {
    cv::Mat n(acc.size(), CV_32F);
    rng.fill(n, cv::RNG::NORMAL, 0, 1);
    cv::GaussianBlur(n, n, cv::Size(0, 0), s);
    cv::Scalar m, sd;
    cv::meanStdDev(n, m, sd);
    acc += n / sd[0];
  }
  cv::Mat out;
  acc.convertTo(out, CV_8U, 30.0, 128.0);
  return out;
}

TEST(Sharpness, EveryMeasureDecreasesWithBlur) {
  const cv::Mat t = texture();
  for (SharpnessMeasure m : kAll) {
    double prev = sharpness(m, t);
    for (double sigma : {0.5, 1.0, 2.0, 4.0, 8.0}) {
      cv::Mat b;
      cv::GaussianBlur(t, b, cv::Size(0, 0), sigma);
      const double s = sharpness(m, b);
      EXPECT_LT(s, prev) << toString(m) << " at sigma " << sigma;
      prev = s;
    }
  }
}

TEST(Sharpness, EightBitAndFloatGiveTheSameValue) {
  const cv::Mat t = texture();
  cv::Mat f;
  t.convertTo(f, CV_32F);
  for (SharpnessMeasure m : kAll)
    EXPECT_NEAR(sharpness(m, t), sharpness(m, f), 1e-6 * sharpness(m, f)) << toString(m);
}

TEST(Sharpness, NormalizedVarianceIsItsDefinition) {
  const cv::Mat t = texture(64, 48);
  // S = 1/(M N mu) sum (I - mu)^2, by a plain double loop.
  double sum = 0, sum2 = 0;
  for (int v = 0; v < t.rows; ++v)
    for (int u = 0; u < t.cols; ++u) sum += t.at<unsigned char>(v, u);
  const double n = static_cast<double>(t.total()), mu = sum / n;
  for (int v = 0; v < t.rows; ++v)
    for (int u = 0; u < t.cols; ++u)
      sum2 += (t.at<unsigned char>(v, u) - mu) * (t.at<unsigned char>(v, u) - mu);
  EXPECT_NEAR(normalizedVariance(t), sum2 / (n * mu), 1e-9 * sum2 / (n * mu));
  // Scale-free in the sense of the seed: doubling the contrast around the mean quadruples the variance.
  cv::Mat a(2, 2, CV_8U), b(2, 2, CV_8U);
  a.at<uchar>(0, 0) = 90, a.at<uchar>(0, 1) = 110, a.at<uchar>(1, 0) = 90, a.at<uchar>(1, 1) = 110;
  b.at<uchar>(0, 0) = 80, b.at<uchar>(0, 1) = 120, b.at<uchar>(1, 0) = 80, b.at<uchar>(1, 1) = 120;
  EXPECT_NEAR(normalizedVariance(a), 100.0 / 100.0, 1e-12);
  EXPECT_NEAR(normalizedVariance(b), 400.0 / 100.0, 1e-12);
}

TEST(Sharpness, GradientEnergyOfARampIsItsSlopeSquared) {
  cv::Mat ramp(20, 30, CV_32F);
  for (int v = 0; v < ramp.rows; ++v)
    for (int u = 0; u < ramp.cols; ++u) ramp.at<float>(v, u) = 3.0f * u + 2.0f * v;
  EXPECT_NEAR(gradientEnergy(ramp), 9.0 + 4.0, 1e-4);
  EXPECT_NEAR(brenner(ramp), 36.0, 1e-4);  // (I(x+2) - I(x))^2 = (2 * 3)^2
}

TEST(Sharpness, ARegionIsMeasuredOnItsOwnPixels) {
  const cv::Mat t = texture();
  const cv::Rect r(40, 30, 100, 80);
  for (SharpnessMeasure m : kAll) {
    EXPECT_NEAR(sharpness(m, t, r), sharpness(m, t(r).clone()), 1e-9 * sharpness(m, t(r).clone()))
        << toString(m);
  }
  // A region partly outside the image is clipped to it.
  const cv::Rect over(t.cols - 50, t.rows - 40, 100, 100);
  const cv::Rect clipped = over & cv::Rect(0, 0, t.cols, t.rows);
  EXPECT_NEAR(normalizedVariance(t, over), normalizedVariance(t(clipped).clone()), 1e-9);
  // Flat regions: no gradient, no variance.
  cv::Mat flat(30, 30, CV_8U, cv::Scalar(100));
  for (SharpnessMeasure m : kAll) EXPECT_EQ(sharpness(m, flat), 0.0) << toString(m);
}

TEST(Sharpness, MisuseIsRefused) {
  const cv::Mat t = texture();
  EXPECT_THROW(normalizedVariance(cv::Mat()), Error);
  EXPECT_THROW(gradientEnergy(cv::Mat(10, 10, CV_8UC3, cv::Scalar(1, 2, 3))), Error);
  EXPECT_THROW(tenengrad(t, cv::Rect(1000, 1000, 10, 10)), Error);
  EXPECT_THROW(gradientEnergy(t, cv::Rect(0, 0, 2, 2)), Error);
  EXPECT_THROW(brenner(t, cv::Rect(0, 0, 2, 10)), Error);
  EXPECT_THROW(sharpnessMeasureFromString("sharpest"), Error);
  for (SharpnessMeasure m : kAll) EXPECT_EQ(sharpnessMeasureFromString(toString(m)), m);
}

cv::Mat randomImage(int rows, int cols, uint32_t seed) {
  std::mt19937 rng(seed);
  cv::Mat img(rows, cols, CV_8UC1);
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) img.at<unsigned char>(y, x) = static_cast<unsigned char>(rng() % 256);
  return img;
}

double meanOf(const cv::Mat& img, const cv::Rect& r) {
  return cv::mean(img(r))[0];
}

TEST(NormalizedTenengrad, EqualsTenengradOverTheMean) {
  const cv::Mat img = randomImage(97, 131, 3);
  const cv::Rect full(0, 0, img.cols, img.rows), roi(10, 5, 40, 30);
  // tenengrad(): cv::Sobel 3x3 in float over the region's interior.
  const double want = tenengrad(img, full) / meanOf(img, full);
  EXPECT_NEAR(normalizedTenengrad(img), want, 1e-5 * want);
  const double want_roi = tenengrad(img, roi) / meanOf(img, roi);
  EXPECT_NEAR(normalizedTenengrad(img, roi), want_roi, 1e-5 * want_roi);
  // Wider than the 2048-pixel chunk of the integer sums.
  const cv::Mat wide = randomImage(5, 4500, 4);
  const double want_wide = tenengrad(wide) / meanOf(wide, cv::Rect(0, 0, wide.cols, wide.rows));
  EXPECT_NEAR(normalizedTenengrad(wide), want_wide, 1e-5 * want_wide);
}

TEST(NormalizedTenengrad, ByHandAndErrors) {
  // A vertical step 0 | 4 in a 3x3 image: at the centre Sx = 4 + 2 * 4 + 4 = 16, Sy = 0; mean 4 * 3 / 9.
  cv::Mat img = (cv::Mat_<unsigned char>(3, 3) << 0, 0, 4, 0, 0, 4, 0, 0, 4);
  EXPECT_DOUBLE_EQ(normalizedTenengrad(img), 256.0 / (4.0 / 3));
  EXPECT_EQ(normalizedTenengrad(cv::Mat(8, 8, CV_8UC1, cv::Scalar(77))), 0.0);
  EXPECT_EQ(normalizedTenengrad(cv::Mat(8, 8, CV_8UC1, cv::Scalar(0))), 0.0);
  EXPECT_THROW(normalizedTenengrad(cv::Mat(2, 8, CV_8UC1, cv::Scalar(1))), Error);
  EXPECT_THROW(normalizedTenengrad(img, cv::Rect(50, 50, 4, 4)), Error);
  // A float image takes the float path: the same definition, and a flat image has none.
  EXPECT_EQ(normalizedTenengrad(cv::Mat(8, 8, CV_32F, cv::Scalar(1))), 0.0);
  cv::Mat img_f;
  img.convertTo(img_f, CV_32F);
  EXPECT_NEAR(normalizedTenengrad(img_f), normalizedTenengrad(img), 1e-9);
  EXPECT_THROW(normalizedTenengrad(cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 1, 1))), Error);
}

}  // namespace
}  // namespace semvs
