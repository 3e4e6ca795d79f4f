// The photometric feature's own pyramid and smoothing, which replace cv::pyrDown and cv::GaussianBlur so
// that the servo's coarse rungs do not allocate, give what those give: cv::pyrDown's bytes exactly, its
// floats and cv::GaussianBlur's within float rounding, and the coarse rungs' normal equations those of the
// OpenCV pipeline the feature used before.
#include "semvs/features/photometric.hpp"
#include "semvs/features/photometric_feature.hpp"
#include "test_support.hpp"

#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <cfloat>
#include <string>
#include <vector>

namespace semvs {
namespace {

// Grey levels reach 255: float rounding of a weighted sum of such values, a few ulps of 256 (2^-15 each).
constexpr double kFloatRounding = 4 * 256 * FLT_EPSILON;

cv::Mat randomImage(int w, int h, int type, unsigned seed) {
  cv::RNG rng(seed);
  cv::Mat m(h, w, type);
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

double maxAbsDifference(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat fa, fb;
  a.convertTo(fa, CV_64F);
  b.convertTo(fb, CV_64F);
  return cv::norm(fa, fb, cv::NORM_INF);
}

// Even and odd sizes, images smaller than the kernel, and the servo's 1024x768 frame.
const std::vector<cv::Size> kSizes = {{1024, 768}, {513, 385}, {37, 23}, {6, 5}, {3, 2}, {1, 1}, {2, 7}};

// PyramidDownsampler against cv::pyrDown on random `type` images of every size in kSizes, within `bound`.
void expectPyrDownOnEverySize(int type, unsigned seed, double bound) {
  PyramidDownsampler down;
  cv::Mat ours;
  for (const cv::Size& s : kSizes) {
    SCOPED_TRACE(std::to_string(s.width) + "x" + std::to_string(s.height));
    const cv::Mat image = randomImage(s.width, s.height, type, seed++);
    cv::Mat theirs;
    cv::pyrDown(image, theirs);
    down.apply(image, &ours);
    ASSERT_EQ(ours.type(), type);
    ASSERT_EQ(ours.size(), theirs.size());
    EXPECT_LE(maxAbsDifference(ours, theirs), bound);
  }
}

TEST(PyramidDownsampler, EqualsCvPyrDownOnBytesExactly) {
  expectPyrDownOnEverySize(CV_8U, 1, 0.0);
}

// Bytes of at least 64 columns take a vectorized path (where the CPU has AVX2): every width around its
// vectors' ends, even and odd, and heights from one row.
TEST(PyramidDownsampler, EqualsCvPyrDownOnBytesExactlyAtTheVectorPathsEdges) {
  PyramidDownsampler down;
  cv::Mat ours;
  unsigned seed = 100;
  for (int w = 60; w <= 132; ++w)
    for (int h : {1, 2, 3, 5, 8}) {
      SCOPED_TRACE(std::to_string(w) + "x" + std::to_string(h));
      const cv::Mat image = randomImage(w, h, CV_8U, seed++);
      cv::Mat theirs;
      cv::pyrDown(image, theirs);
      down.apply(image, &ours);
      ASSERT_EQ(ours.size(), theirs.size());
      EXPECT_EQ(maxAbsDifference(ours, theirs), 0.0);
    }
}

TEST(PyramidDownsampler, EqualsCvPyrDownOnFloatsWithinFloatRounding) {
  expectPyrDownOnEverySize(CV_32F, 11, kFloatRounding);
}

TEST(PyramidDownsampler, InPlaceEqualsCvPyrDown) {
  cv::Mat image = randomImage(101, 64, CV_8U, 5);
  cv::Mat theirs;
  cv::pyrDown(image, theirs);
  PyramidDownsampler().apply(image, &image);
  ASSERT_EQ(image.size(), theirs.size());
  EXPECT_EQ(maxAbsDifference(image, theirs), 0.0);
}

// The smoothing, seen through the desired image a reference keeps (the current image goes through the same
// function: the last test compares the equations).
TEST(PhotometricSmoothing, EqualsGaussianBlurReflectWithinFloatRounding) {
  unsigned seed = 21;
  for (const double sigma : {0.6, 1.0, 2.5}) {
    for (const int type : {CV_8U, CV_32F}) {
      for (const cv::Size s : {cv::Size(256, 192), cv::Size(31, 24)}) {
        SCOPED_TRACE("sigma " + std::to_string(sigma) + (type == CV_8U ? " bytes " : " floats ") +
                     std::to_string(s.width) + "x" + std::to_string(s.height));
        const cv::Mat image = randomImage(s.width, s.height, type, seed++);
        PhotometricOptions o;
        o.smoothing_sigma = sigma;
        const CameraModel cam{CameraModelKind::kParallel,
                              1e6,
                              1e6,
                              (s.width - 1) / 2.0,
                              (s.height - 1) / 2.0,
                              {},
                              static_cast<unsigned>(s.width),
                              static_cast<unsigned>(s.height)};
        const PhotometricReference ref(image, cam, DepthPlane::constant(5e-3, cam.kind), o);
        cv::Mat f, theirs;
        image.convertTo(f, CV_32F);
        cv::GaussianBlur(f, theirs, cv::Size(0, 0), sigma, sigma, cv::BORDER_REFLECT);
        ASSERT_EQ(ref.desiredImage().size(), theirs.size());
        EXPECT_LE(maxAbsDifference(ref.desiredImage(), theirs), kFloatRounding);
      }
    }
  }
}

// The equations of every rung of the servo's default pyramid against what the feature computed with
// OpenCV: references binned by cv::pyrDown in float and smoothed by cv::GaussianBlur, frames binned by
// cv::pyrDown in bytes, converted and smoothed the same.
TEST(PhotometricPyramidFeature, RungEquationsEqualTheOpenCVPipelineWithinFloatRounding) {
  const cv::Mat plus = randomImage(1024, 768, CV_32F, 31), minus = randomImage(1024, 768, CV_32F, 32);
  cv::Mat smooth_plus;
  cv::GaussianBlur(plus, smooth_plus, cv::Size(0, 0), 3.0);
  // The frame: the desired image moved by a fraction of a pixel, in bytes, as the servo's frames are.
  cv::Mat moved, smooth_frame;
  const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, 0.7, 0, 1, -0.4);
  cv::warpAffine(smooth_plus, moved, shift, smooth_plus.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  moved.convertTo(smooth_frame, CV_8U);
  const CameraModel cam{CameraModelKind::kParallel, 8.97e6, 8.95e6, 511.5, 383.5, {}, 1024, 768};
  const DepthPlane plane = DepthPlane::fromPose(vpHomogeneousMatrix(1e-6, -2e-6, 5e-3, 0.05, -0.08, 0.3),
                                                CameraModelKind::kParallel);
  const std::vector<PhotometricLevel> levels = {
      {2, 1.0, GradientSource::kMean}, {1, 1.0, GradientSource::kMean}, {0, 0.0, GradientSource::kDesired}};
  PhotometricPyramidFeature feature(smooth_plus, minus, cam, plane, levels);
  for (int rung = 0; rung < static_cast<int>(levels.size()); ++rung) {
    const PhotometricLevel& l = levels[static_cast<std::size_t>(rung)];
    SCOPED_TRACE("level " + std::to_string(l.level));
    cv::Mat desired = smooth_plus.clone(), current = smooth_frame.clone();
    for (int k = 0; k < l.level; ++k) {
      cv::pyrDown(desired, desired);
      cv::pyrDown(current, current);
    }
    current.convertTo(current, CV_32F);
    if (l.smoothing_sigma > 0) {
      cv::GaussianBlur(desired, desired, cv::Size(0, 0), l.smoothing_sigma, l.smoothing_sigma,
                       cv::BORDER_REFLECT);
      cv::GaussianBlur(current, current, cv::Size(0, 0), l.smoothing_sigma, l.smoothing_sigma,
                       cv::BORDER_REFLECT);
    }
    PhotometricOptions o;
    o.gradient = l.gradient;
    o.border = std::max(4, 10 >> l.level);
    const PhotometricReference opencv(desired, cam.atLevel(l.level), plane, o);
    FeatureEquations expected, eq;
    opencv.accumulate(current, &expected);
    feature.compute(smooth_frame, +1, rung, &eq);
    EXPECT_EQ(eq.count, expected.count);
    // Images equal within float rounding (1e-7 of their range) move the sums by as much.
    EXPECT_LT(test::relativeError(eq.JtJ, expected.JtJ), 1e-6);
    EXPECT_LT(test::relativeError(eq.Jte, expected.Jte), 1e-5);
    EXPECT_NEAR(eq.squared_error, expected.squared_error, 1e-6 * expected.squared_error);
  }
}

}  // namespace
}  // namespace semvs
