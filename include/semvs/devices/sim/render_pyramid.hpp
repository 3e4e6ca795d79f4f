#pragma once
// Pre-filtered levels of a raster texture for the simulated SEM's renderer. Level 0 is the raster (a
// background margin around it, so that coarse levels fade into the background instead of reflecting the
// texture), level k + 1 = cv::pyrDown(level k). The continuous texture is the bilinear interpolation of
// level 0; level k adds a known blur to it (variance()), which the renderer subtracts from the blur it must
// still apply, so that the total blur is the beam's whatever level is used.

#include <opencv2/core/mat.hpp>

#include <vector>

namespace semvs {

struct TexturePyramid {
  std::vector<cv::Mat> levels;   // CV_32F, grey in [0, 1]
  std::vector<cv::Mat> levels8;  // the same rounded to CV_8U (255 = 1): the renderer warps these at full
                                 // image resolution, where cv::warpAffine is about twice as fast on 8 bits
  double pixel_size = 0;         // metres per texel of level 0
  // Sample coordinates of the centre of texel (0, 0), the same for every level because cv::pyrDown puts
  // destination texel x on source texel 2x: texel (x, y) of level k is at (x0 + x t_k, y0 - y t_k).
  double x0 = 0, y0 = 0;
  double background = 0.5;

  double texel(int k) const { return pixel_size * static_cast<double>(1 << k); }
  // Blur variance (m^2) of level k sampled bilinearly, relative to level 0 sampled bilinearly:
  // t0^2 (4^k - 1) / 3 from the pyrDown kernels (variance 1 texel^2 each) plus (t_k^2 - t0^2) / 6 from the
  // coarser bilinear interpolation (a tent of half-width t has variance t^2 / 6).
  double variance(int k) const;
  int numLevels() const { return static_cast<int>(levels.size()); }

  // grey: CV_8U (0..255) or CV_32F (0..1), single channel. Levels stop when the smaller side is under
  // min_size texels.
  static TexturePyramid build(const cv::Mat& grey, double pixel_size, double background, int min_size = 16);
};

}  // namespace semvs
