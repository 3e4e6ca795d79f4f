#include "semvs/features/sharpness.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdint>
#include <string>

namespace semvs {
namespace {

cv::Mat regionAsFloat(const cv::Mat& image, const cv::Rect& roi) {
  if (image.empty()) throw Error("sharpness: empty image");
  if (image.channels() != 1) throw Error("sharpness: expected a single-channel image");
  const cv::Rect r = roi.area() > 0 ? (roi & cv::Rect(0, 0, image.cols, image.rows))
                                    : cv::Rect(0, 0, image.cols, image.rows);
  if (r.area() <= 0) throw Error("sharpness: the region does not overlap the image");
  cv::Mat f;
  image(r).convertTo(f, CV_32F);
  return f;
}

double meanOfSquares(const cv::Mat& m) {
  return cv::sum(m.mul(m))[0] / static_cast<double>(m.total());
}

// The interior of a filtered region: OpenCV's border extrapolation would add edges that are not in the image.
cv::Mat interior(const cv::Mat& m, int margin) {
  if (m.cols <= 2 * margin || m.rows <= 2 * margin) throw Error("sharpness: region too small for the filter");
  return m(cv::Rect(margin, margin, m.cols - 2 * margin, m.rows - 2 * margin));
}

// Normalized variance of an 8-bit region in one pass of exact integer sums, without allocating: this is the
// per-frame measure of the dynamic autofocus (1 ms budget per 1024x768 frame).
double normalizedVarianceU8(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Rect full(0, 0, image.cols, image.rows);
  const cv::Rect r = roi.area() > 0 ? (roi & full) : full;
  if (image.empty() || r.area() <= 0)
    throw Error("normalizedVariance: empty image or region outside the image");
  uint64_t sum = 0, sum2 = 0;
  for (int y = r.y; y < r.y + r.height; ++y) {
    const unsigned char* p = image.ptr<unsigned char>(y) + r.x;
    // Chunks of at most 65536 pixels keep the uint32 sum of squares exact (65536 * 255^2 < 2^32); the inner
    // loop then vectorises.
    for (int x0 = 0; x0 < r.width; x0 += 65536) {
      const int x1 = std::min(r.width, x0 + 65536);
      uint32_t s = 0, s2 = 0;
      for (int x = x0; x < x1; ++x) {
        const uint32_t v = p[x];
        s += v;
        s2 += v * v;
      }
      sum += s;
      sum2 += s2;
    }
  }
  const double n = static_cast<double>(r.area());
  const double mu = static_cast<double>(sum) / n;
  if (mu <= 0) return 0.0;
  // n sum2 - sum^2 exactly (128-bit) before dividing, so that a flat image gives exactly 0.
  const unsigned __int128 num = static_cast<unsigned __int128>(sum2) * static_cast<uint64_t>(r.area()) -
                                static_cast<unsigned __int128>(sum) * sum;
  return static_cast<double>(num) / (n * n) / mu;
}

double normalizedTenengradU8(const cv::Mat& image, const cv::Rect& roi) {
  if (image.empty() || image.type() != CV_8UC1)
    throw Error("normalizedTenengrad: expected a non-empty 8-bit single-channel image");
  const cv::Rect full(0, 0, image.cols, image.rows);
  const cv::Rect r = roi.area() > 0 ? (roi & full) : full;
  if (r.width < 3 || r.height < 3) throw Error("normalizedTenengrad: region outside the image or below 3x3");
  const int w = r.width;
  uint64_t energy = 0, sum = 0;
  // Every pixel of the region for the mean, the interior for the gradient (no invented border).
  for (int y = r.y; y < r.y + r.height; ++y) {
    const unsigned char* b = image.ptr<unsigned char>(y) + r.x;
    uint32_t s = 0;  // width * 255 < 2^32 for any width below 16 million pixels
    for (int x = 0; x < w; ++x) s += b[x];
    sum += s;
  }
  for (int y = r.y + 1; y + 1 < r.y + r.height; ++y) {
    const unsigned char* __restrict a = image.ptr<unsigned char>(y - 1) + r.x;
    const unsigned char* __restrict b = image.ptr<unsigned char>(y) + r.x;
    const unsigned char* __restrict c = image.ptr<unsigned char>(y + 1) + r.x;
    // |gx|, |gy| <= 1020, so gx^2 + gy^2 <= 2080800: chunks of 1024 pixels keep the int32 sum exact
    // (< 2^31) and the inner loop vectorises (16-bit lanes for the differences, 32-bit for the squares).
    for (int x0 = 1; x0 + 1 < w; x0 += 1024) {
      const int x1 = std::min(w - 1, x0 + 1024);
      int32_t e = 0;
      for (int x = x0; x < x1; ++x) {
        const int16_t gx =
            static_cast<int16_t>((a[x + 1] - a[x - 1]) + 2 * (b[x + 1] - b[x - 1]) + (c[x + 1] - c[x - 1]));
        const int16_t gy =
            static_cast<int16_t>((c[x - 1] + 2 * c[x] + c[x + 1]) - (a[x - 1] + 2 * a[x] + a[x + 1]));
        e += static_cast<int32_t>(gx) * gx + static_cast<int32_t>(gy) * gy;
      }
      energy += static_cast<uint64_t>(e);
    }
  }
  const double mu = static_cast<double>(sum) / r.area();
  if (mu <= 0) return 0.0;
  const double interior = static_cast<double>(w - 2) * (r.height - 2);
  return static_cast<double>(energy) / interior / mu;
}

}  // namespace

const char* toString(SharpnessMeasure m) {
  switch (m) {
    case SharpnessMeasure::kGradientEnergy:
      return "gradient_energy";
    case SharpnessMeasure::kNormalizedVariance:
      return "normalized_variance";
    case SharpnessMeasure::kTenengrad:
      return "tenengrad";
    case SharpnessMeasure::kLaplacianEnergy:
      return "laplacian";
    case SharpnessMeasure::kBrenner:
      return "brenner";
    case SharpnessMeasure::kNormalizedTenengrad:
      return "normalized_tenengrad";
  }
  return "?";
}

SharpnessMeasure sharpnessMeasureFromString(const std::string& name) {
  for (SharpnessMeasure m : {SharpnessMeasure::kGradientEnergy, SharpnessMeasure::kNormalizedVariance,
                             SharpnessMeasure::kTenengrad, SharpnessMeasure::kLaplacianEnergy,
                             SharpnessMeasure::kBrenner, SharpnessMeasure::kNormalizedTenengrad})
    if (name == toString(m)) return m;
  throw Error("sharpness measure '" + name +
              "': expected gradient_energy, normalized_variance, tenengrad, laplacian, brenner or "
              "normalized_tenengrad");
}

double gradientEnergy(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  if (f.cols < 3 || f.rows < 3) throw Error("gradientEnergy: region smaller than 3x3");
  // Central differences on the interior: (I(x+1) - I(x-1)) / 2.
  const cv::Mat ix =
      (f(cv::Rect(2, 1, f.cols - 2, f.rows - 2)) - f(cv::Rect(0, 1, f.cols - 2, f.rows - 2))) * 0.5;
  const cv::Mat iy =
      (f(cv::Rect(1, 2, f.cols - 2, f.rows - 2)) - f(cv::Rect(1, 0, f.cols - 2, f.rows - 2))) * 0.5;
  return meanOfSquares(ix) + meanOfSquares(iy);
}

double normalizedVariance(const cv::Mat& image, const cv::Rect& roi) {
  if (image.type() == CV_8UC1) return normalizedVarianceU8(image, roi);
  const cv::Mat f = regionAsFloat(image, roi);
  cv::Scalar mean, stddev;
  cv::meanStdDev(f, mean, stddev);
  if (mean[0] <= 0) return 0.0;
  return stddev[0] * stddev[0] / mean[0];
}

double normalizedVariance(const vpImage<unsigned char>& image, const cv::Rect& roi) {
  return normalizedVarianceU8(asMat(image), roi);
}

double tenengrad(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  cv::Mat gx, gy;
  cv::Sobel(f, gx, CV_32F, 1, 0, 3);
  cv::Sobel(f, gy, CV_32F, 0, 1, 3);
  return meanOfSquares(interior(gx, 1)) + meanOfSquares(interior(gy, 1));
}

double normalizedTenengrad(const cv::Mat& image, const cv::Rect& roi) {
  if (image.type() == CV_8UC1) return normalizedTenengradU8(image, roi);
  const double mu = cv::mean(regionAsFloat(image, roi))[0];
  return mu > 0 ? tenengrad(image, roi) / mu : 0.0;
}

double laplacianEnergy(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  cv::Mat lap;
  cv::Laplacian(f, lap, CV_32F, 1);
  return meanOfSquares(interior(lap, 1));
}

double brenner(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  if (f.cols < 3) throw Error("brenner: region narrower than 3 pixels");
  const cv::Mat d = f(cv::Rect(2, 0, f.cols - 2, f.rows)) - f(cv::Rect(0, 0, f.cols - 2, f.rows));
  return meanOfSquares(d);
}

double sharpness(SharpnessMeasure m, const cv::Mat& image, const cv::Rect& roi) {
  switch (m) {
    case SharpnessMeasure::kGradientEnergy:
      return gradientEnergy(image, roi);
    case SharpnessMeasure::kNormalizedVariance:
      return normalizedVariance(image, roi);
    case SharpnessMeasure::kTenengrad:
      return tenengrad(image, roi);
    case SharpnessMeasure::kLaplacianEnergy:
      return laplacianEnergy(image, roi);
    case SharpnessMeasure::kBrenner:
      return brenner(image, roi);
    case SharpnessMeasure::kNormalizedTenengrad:
      return normalizedTenengrad(image, roi);
  }
  return 0.0;
}

cv::Mat asMat(const vpImage<unsigned char>& image) {
  return cv::Mat(static_cast<int>(image.getHeight()), static_cast<int>(image.getWidth()), CV_8UC1,
                 const_cast<unsigned char*>(image.bitmap));
}

}  // namespace semvs
