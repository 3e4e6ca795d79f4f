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

#include "semvs/camera/camera_model.hpp"
#include "semvs/devices/sim/render_pyramid.hpp"
#include "semvs/features/defocus.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <opencv2/core/mat.hpp>

#include <vector>

namespace semvs {

// What the renderer images through: the library's camera model for pixel <-> sample plane, and beside it
// the beam and the focus plane. The camera frame is the SEM frame c moved along the optical axis to
// cZ = camera_z: a parallel camera projects alike from anywhere on the axis (the simulator puts it at 0), a
// perspective camera has its projection centre there. Poses and depths stay in the SEM frame c.
struct RenderGeometry {
  CameraModel camera = defaultCamera();
  double camera_z = 0;  // cZ of the camera frame's origin, metres
  // sigma = beam.sigmaPixels(cZ - focus_z); beam.pixel_size is the pixel's footprint on the sample (for a
  // perspective camera the one on its reference plane: the blur's scale does not follow the depth).
  BeamModel beam = {3e-3, 5.6e-8, 1 / 8.97e6};
  double focus_z = 5e-3;  // cZ of the focus plane (the working distance)

  int width() const { return static_cast<int>(camera.width); }
  int height() const { return static_cast<int>(camera.height); }
  // Throws semvs::Error naming the field: the camera's (CameraModel::validate), a distortion (the renderer
  // does not apply one), the beam's, camera_z or focus_z not finite.
  void validate() const;
  // 1024 x 768, parallel, 8.97e6 pixels per metre (the default scene's 1000x), pixel centres at integers.
  static CameraModel defaultCamera();
};

class PlaneRenderer {
 public:
  // Blur beyond this sigma (pixels) is rendered at this sigma: the frame is then flat but for the texture's
  // largest features, and its time (about 4 s for 1024 x 768) and memory stay bounded. Scene files keep
  // their frames below a quarter of it (io/scene.hpp); a focus sweep far from focus can reach it.
  static constexpr double kMaxSigmaPixels = 1024;

  // Renders rows [row0, row1) of *out (resized to height x width CV_32F if needed; other rows untouched)
  // for the sample pose cMs: gain * grey + offset, grey in [0, 1]. Pixels whose line of sight misses the
  // plane get the background. Throws semvs::Error for a geometry RenderGeometry::validate refuses.
  void render(const TexturePyramid& texture, const RenderGeometry& g, const vpHomogeneousMatrix& cMs,
              int row0, int row1, cv::Mat* out, double gain = 1.0, double offset = 0.0);

  // cZ of the plane point seen at pixel (u, v); false if the line of sight misses the plane. Throws as
  // render().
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
