#pragma once
// The Gaussian defocus model of the SEM (docs/physics.md, Cui & Marchand) and the derivatives of the gradient
// energy it gives, for the depth part of the hybrid law.
//
// Beam: d(f) = sqrt(d0^2 + (2 alpha f)^2), alpha = A / (2 WD), f = W - cZ the focus error of a point;
// PSF sigma(f) = d(f) / 2.3548 / pixel size (pixels), the same model as the simulator.
// Blur: an image I = I0 (*) g_sigma obeys the heat equation dI/d(sigma^2) = 1/2 lap(I), so the gradient
// energy G = mean |grad I|^2 has
//   dG/d(sigma^2) = -mean(grad I . grad lap I) = -mean |grad of the gradient|^2 ("Laplacian energy" of
//   the gradient),   dG/dsigma = 2 sigma dG/d(sigma^2).
// Both come from the current image alone; the model enters only through sigma(f) and dsigma/df.
//
// Because sigma^2 is a quadratic in f, two frames at W + delta and W - delta have
//   sigma+^2 - sigma-^2 = 16 alpha^2 delta f / (2.3548 p)^2,
// linear in the signed focus error f whatever d0 is, and the same whatever common smoothing is applied to
// both frames: the focus wobble tells the side of focus and the distance to it (focusErrorFromWobble).

#include <opencv2/core/mat.hpp>

namespace semvs {

constexpr double kFwhmToSigma = 2.3548200450309493;  // 2 sqrt(2 ln 2)

struct BeamModel {
  double alpha = 3e-3;         // beam convergence half-angle, radians (A / (2 WD))
  double probe_size = 55e-9;   // d0, metres: the beam diameter at focus
  double pixel_size = 111e-9;  // metres per pixel on the sample

  // A simulated SEM's model at its settings: beamModelFromSettings (devices/sim/beam_from_settings.hpp).
  void validate() const;  // throws semvs::Error naming the bad field

  double diameter(double f) const;     // metres
  double sigmaPixels(double f) const;  // PSF sigma in pixels
  double dSigmaDf(double f) const;     // pixels per metre of focus error
  // sigma^2(f + delta) - sigma^2(f - delta) per metre of f, pixels^2 / m: 16 alpha^2 delta / (2.3548 p)^2.
  double wobbleVarianceSlope(double delta) const;
};

// What one pass over an image gives for the depth law. All means are over the same interior pixels.
struct DefocusMeasures {
  double gradient_energy = 0;  // G = mean(Ix^2 + Iy^2), central differences (as sharpness.hpp)
  double dG_dvariance = 0;     // dG/d(sigma^2) from the heat equation, grey^2 / px^2 per px^2 (<= 0)
  long count = 0;
  // dG/dsigma at the image's total blur sigma (pixels).
  double dG_dsigma(double sigma) const { return 2 * sigma * dG_dvariance; }
};

// Computes G and (if with_slope) dG/d(sigma^2) over `roi` (empty: whole image) of a CV_8U or CV_32F image,
// skipping `border` pixels (>= 3). Does not allocate.
DefocusMeasures measureDefocus(const cv::Mat& image, const cv::Rect& roi = cv::Rect(), int border = 3,
                               bool with_slope = true);

// The image binned by 2^levels x 2^levels blocks (block means, CV_32F) into *out, reusing its buffer: the
// image the servo measures depth on (binning averages the scan noise; the pixel size becomes 2^levels p).
// Rows and columns that do not fill a block are dropped.
void binImage(const cv::Mat& image, int levels, cv::Mat* out);

// Separable Gaussian smoothing of a CV_32F or CV_8U image (reflected borders) into a CV_32F *out, using *tmp
// for the row pass's latest rows (as many as the kernel has taps); both buffers are reused, so repeated
// calls on same-size images do not allocate. An 8-bit image gives the float result of its float conversion,
// bit for bit, without the copy.
void gaussianSmooth(const cv::Mat& image, double sigma, cv::Mat* tmp, cv::Mat* out);
// The same pass with the kernel given: `taps` (odd) weights centred on the pixel, e.g.
// cv::getGaussianKernel's (the photometric feature's smoothing, equal to cv::GaussianBlur's without its
// allocations).
void separableSmooth(const cv::Mat& image, const float* kernel, int taps, cv::Mat* tmp, cv::Mat* out);

// The sharpness measures of one frame that the servo's depth law uses (docs/servo.md):
//   G      gradient energy of the frame binned 2^level (precise near the goal, slope taken elsewhere)
//   G_far, dG_dvariance_far  on the frame binned 2^far_level and smoothed: the noise no longer dominates
//          the slope, so a pair gives a focus error that stays monotonic far from focus.
struct WobbleSample {
  double G = 0;
  double G_far = 0;
  double dG_dvariance_far = 0;
};

class WobbleMeter {
 public:
  explicit WobbleMeter(int level = 1, int far_level = 2, double far_smoothing = 1.0);
  // CV_8U or CV_32F frame; allocation-free after the first call for a given frame size.
  WobbleSample measure(const cv::Mat& frame);
  int level() const { return level_; }
  int farLevel() const { return far_level_; }

 private:
  int level_, far_level_;
  double far_smoothing_;
  cv::Mat fine_, far_, tmp_, far_smooth_;
};

// Signed focus error of the scene from two frames of it taken at working distances W + delta and W - delta
// (f = W - cZ, so f > 0 when the sample is nearer than the focus plane): f = (G+ - G-) / (dG/dvar
// averaged over the two frames) / wobbleVarianceSlope(delta). Returns NaN if dG/dvar is not negative
// (a blank frame).
double focusErrorFromWobble(const DefocusMeasures& plus, const DefocusMeasures& minus, const BeamModel& beam,
                            double delta);
// The same with the slope dG/dvar given (the servo uses the desired images' one, measured on low-noise
// frames, for the current pair as well: the noise's own gradient energy would otherwise inflate it).
double focusErrorFromWobble(double G_plus, double G_minus, double dG_dvariance, const BeamModel& beam,
                            double delta);

}  // namespace semvs
