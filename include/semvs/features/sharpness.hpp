#pragma once
// Image sharpness measures, over the whole image or a region. Each takes an 8-bit or 32-bit float
// single-channel cv::Mat (a vpImage<unsigned char> converts without copy with asMat()).
//   gradient energy   G = sum (Ix^2 + Iy^2)        (Cui & Marchand; central differences, per pixel mean)
//   normalized var.   S = 1/(M N mu) sum (I - mu)^2     (Kudryavtsev et al.)
//   Tenengrad         mean of Sobel magnitude^2
//   Laplacian energy  mean of (Laplacian)^2
//   Brenner           mean of (I(x+2) - I(x))^2
// Sums over pixels are divided by the pixel count (except S, which is defined as a mean already) so that a
// region and the whole image are on the same scale; the ratios between images are those of the
// papers' (docs/references.md).
// Filtered measures (Tenengrad, Laplacian) use the region's interior only, so that no border is invented.

#include <visp3/core/vpImage.h>

#include <opencv2/core/mat.hpp>

#include <string>

namespace semvs {

enum class SharpnessMeasure {
  kGradientEnergy,
  kNormalizedVariance,
  kTenengrad,
  kLaplacianEnergy,
  kBrenner,
  kNormalizedTenengrad,
};
const char* toString(SharpnessMeasure m);
// Parses "gradient_energy", "normalized_variance", "tenengrad", "laplacian", "brenner",
// "normalized_tenengrad"; throws semvs::Error.
SharpnessMeasure sharpnessMeasureFromString(const std::string& name);

// An empty roi means the whole image.
double gradientEnergy(const cv::Mat& image, const cv::Rect& roi = cv::Rect());
// On an 8-bit image: one pass of exact integer sums, no allocation (the dynamic autofocus' hot path).
double normalizedVariance(const cv::Mat& image, const cv::Rect& roi = cv::Rect());
double normalizedVariance(const vpImage<unsigned char>& image, const cv::Rect& roi = cv::Rect());
double tenengrad(const cv::Mat& image, const cv::Rect& roi = cv::Rect());
// Tenengrad over the region's mean grey level, T = mean over the interior of (Sx^2 + Sy^2) / mu (3x3 Sobel,
// unscaled): insensitive to brightness. On an 8-bit image in exact integer sums without allocating (0.4 ms on
// 1024x768): the improved dynamic autofocus' per-frame measure, whose ln has 1.6x the defocus response per
// unit of frame noise of the normalized variance's on the simulated SEM (docs/autofocus.md).
double normalizedTenengrad(const cv::Mat& image, const cv::Rect& roi = cv::Rect());
double laplacianEnergy(const cv::Mat& image, const cv::Rect& roi = cv::Rect());
double brenner(const cv::Mat& image, const cv::Rect& roi = cv::Rect());
double sharpness(SharpnessMeasure m, const cv::Mat& image, const cv::Rect& roi = cv::Rect());

// A cv::Mat header over a ViSP image (no copy).
cv::Mat asMat(const vpImage<unsigned char>& image);

}  // namespace semvs
