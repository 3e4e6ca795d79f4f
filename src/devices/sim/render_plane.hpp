#pragma once
// The simulated SEM's renderer: a textured plane seen under parallel (or perspective) projection, with a
// Gaussian defocus blur per pixel from that pixel's own distance to the focus plane.
//
// Blur model: the beam's diameter d(dz) = sqrt(d0^2 + (2 alpha dz)^2) is taken as the FWHM of a Gaussian,
// sigma = d / 2.3548 on the sample, and each pixel is the mean over its own square footprint (the detector
// integrates while the beam sweeps the pixel), so a pixel = texture (*) box(pixel) (*) Gaussian(sigma), then
// sampled. Near focus the box is applied exactly, to a copy of the texture cached per pixel size (without it
// an edge's sub-pixel position would alias onto the pixel grid), kept as 8 bits for speed (so noise-free
// renders near focus are exact to 1/255 of the texture's range); for larger blurs the box is folded into
// the Gaussian as its variance 1/12 px^2. A frame (or band) whose sigma is nearly uniform is rendered once:
// the texture level whose own blur fits under sigma^2 is warped (cv::warpAffine / warpPerspective) to a grid
// 1, 2, 4 or 8 times coarser than the image when sigma allows it, the remaining variance is applied there
// by a separable kernel of exact discrete variance, and the result is upsampled bilinearly, the upsampling's
// variance (F^2 / 6) having been taken off beforehand. A tilted plane is rendered at a ladder of sigmas a
// factor sqrt(2) apart (each only over the rows and columns that need it) and blended per pixel, linearly
// in variance.

#include "semvs/devices/sim/render_pyramid.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <opencv2/core/mat.hpp>

#include <vector>

namespace semvs {

struct RenderGeometry {
  int width = 1024, height = 768;
  double px = 8.97e6, py = 8.97e6;  // pixels per metre on the focus plane
  double u0 = 511.5, v0 = 383.5;    // image centre: pixel centres at integer coordinates
  bool perspective = false;
  double centre_z = -15e-3;   // perspective: cZ of the projection centre (on the optical axis)
  double reference_z = 5e-3;  // perspective: px, py hold on the plane cZ = reference_z
  double focus_z = 5e-3;      // cZ of the focus plane (the working distance)
  double alpha = 3e-3;        // beam convergence half-angle, radians
  double d0 = 5.6e-8;         // probe diameter at focus (FWHM), metres

  // Blur sigma in image pixels at a focus error dz (metres).
  double sigmaPixels(double dz) const;
};

class PlaneRenderer {
 public:
  // Blur beyond this sigma (pixels) is rendered at this sigma: the frame is then flat but for the texture's
  // largest features, and its time (about 4 s for 1024 x 768) and memory stay bounded. Scene files keep
  // their frames below a quarter of it (io/scene.hpp); a focus sweep far from focus can reach it.
  static constexpr double kMaxSigmaPixels = 1024;

  // Renders rows [row0, row1) of *out (resized to height x width CV_32F if needed; other rows untouched)
  // for the sample pose cMs: gain * grey + offset, grey in [0, 1]. Pixels whose line of sight misses the
  // plane get the background.
  void render(const TexturePyramid& texture, const RenderGeometry& g, const vpHomogeneousMatrix& cMs,
              int row0, int row1, cv::Mat* out, double gain = 1.0, double offset = 0.0);

  // cZ of the plane point seen at pixel (u, v); false if the line of sight misses the plane.
  static bool depthAt(const RenderGeometry& g, const vpHomogeneousMatrix& cMs, double u, double v,
                      double* cZ);

  // Discrete symmetric kernel with variance `variance` (pixels^2): 3 taps below 0.4, else a sampled
  // Gaussian whose sigma is solved so that the discrete variance is exact. The variance is taken within
  // [0, kMaxSigmaPixels^2] (NaN as 0).
  static void varianceKernel(double variance, std::vector<float>* kernel);
  // Symmetric 9-tap kernel whose transfer function is the Gaussian's of variance `variance` (pixels^2,
  // taken within [0, 0.4]) up to the Nyquist frequency (its truncated Fourier series). Near focus, where
  // the 3-tap kernel of varianceKernel has the right variance but a transfer function 25 % short of the
  // Gaussian's attenuation at 0.3 cycles per pixel.
  static void gaussianTransferKernel(double variance, std::vector<float>* kernel);

 private:
  struct Map;  // pixel -> sample coordinates and depth for one pose
  void renderUniform(const TexturePyramid& texture, const RenderGeometry& g, const Map& map, double sigma,
                     int row0, int row1, int col0, int col1, cv::Mat* dst, double gain, double offset);

  // The texture level (box_level_index_) filtered by a box of one image pixel, for pixel size box_pixel_,
  // as 8 bits.
  const cv::Mat& boxLevel(const TexturePyramid& texture, double pixel, int* level);

  cv::Mat low_, blurred_, up_, variance_map_;
  cv::Mat box_level_;
  const TexturePyramid* box_texture_ = nullptr;
  double box_pixel_ = 0;
  double box_excess_variance_ = 0;  // pixels^2: the box level's weights' variance less the box's
  int box_level_index_ = 0;
  std::vector<cv::Mat> ladder_;
  std::vector<float> kernel_, kernel_x_;
};

}  // namespace semvs
