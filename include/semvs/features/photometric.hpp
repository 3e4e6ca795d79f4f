#pragma once
// The photometric feature (Collewet and Marchand): the image itself, s = I, with the interaction of each
// pixel from brightness constancy, dI/dt = -grad(I) . dx/dt (docs/physics.md):
//   parallel    L = [Ix, Iy, 0, -Iy Z, Ix Z, Iy x - Ix y]          x = cX, y = cY (metres)
//   perspective L = ViSP's vpFeatureLuminance rows                  x = cX/cZ, y = cY/cZ
// Ix, Iy are the gradient per unit of x, y (grey levels per metre for the parallel model), measured with
// ViSP's 7-tap derivative filter so that the perspective rows equal vpFeatureLuminance's on the same image.
// Z per pixel comes from the plane of the sample (DepthPlane), in practice the desired pose's.
//
// Two ways to use it: PhotometricReference::accumulate() fills J^T J (6x6), J^T e and |e|^2 in one pass
// without the N x 6 matrix (the servo's hot path), and photometricInteraction() builds the explicit
// N x 6 matrix for tests and for comparison with ViSP.

#include "semvs/camera/camera_model.hpp"

#include <visp3/core/vpColVector.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpMatrix.h>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include <vector>

namespace semvs {

// Which image's gradient the interaction uses. kDesired keeps J^T J constant (Collewet's choice, and the
// fastest: only J^T e is recomputed); kMean is the ESM-like average, which has a wider convergence domain;
// kCurrent is the textbook current-image interaction.
enum class GradientSource { kDesired, kCurrent, kMean };

// Depth of the sample plane seen through each pixel, affine in x, y:
//   parallel:    Z = a + b x + c y
//   perspective: 1/Z = a + b x + c y
struct DepthPlane {
  double a = 1, b = 0, c = 0;
  static DepthPlane constant(double Z, CameraModelKind kind);
  // The plane z_s = 0 of a sample at pose cMs (frame s in the SEM frame c). Throws semvs::Error if the
  // plane is seen edge-on.
  static DepthPlane fromPose(const vpHomogeneousMatrix& cMs, CameraModelKind kind);
  double depth(double x, double y, CameraModelKind kind) const;
};

struct PhotometricOptions {
  GradientSource gradient = GradientSource::kDesired;
  // Pixels skipped on each side (ViSP's vpFeatureLuminance uses 10). At least 3 for the 7-tap filter.
  int border = 10;
  // Region of interest (empty: the whole image); intersected with the image minus the border.
  cv::Rect roi;
  // Optional mask (CV_8U, the image's size, non-zero = used); empty: all pixels of the region.
  cv::Mat mask;
  // Gaussian pre-smoothing applied to both images before anything else (pixels; 0: none): what
  // cv::GaussianBlur(image, Size(0, 0), sigma, sigma, BORDER_REFLECT) gives a float image. Widens the
  // convergence domain and lowers the weight of the noise at the price of precision.
  double smoothing_sigma = 0;
  // Keeps a 16-bit copy of the desired image (in 1/128 grey level steps) and of its gradients (each row in
  // steps of its largest value / 32767) for accumulate() with the desired gradient on an 8-bit frame
  // without a mask: that pass streams the references from memory, and 16 bits halve what it reads
  // (7 bytes a pixel with the frame's instead of 13). The error moves by at most 1/256 grey level (none
  // for a mean of 2^k 8-bit frames, k <= 7) and each gradient by half a step, 1.5e-5 of its row's
  // largest; J^T J stays the float gradients' (sixteenBitBound() gives the bound on J^T e, e^T e). A
  // desired image outside [0, 32767/128] grey levels keeps the float pass.
  bool sixteen_bit_desired = false;

  void validate() const;  // throws semvs::Error naming the bad field
};

// What a feature of the servo gives its law: J^T J, J^T e and e^T e of its error e over `count` samples,
// with J the interaction (camera twist at c's origin, in c: e + J d = 0 for the camera displacement d that
// cancels e), and the measured noise of e (the feature says how; 0: not measured).
struct FeatureEquations {
  Eigen::Matrix<double, 6, 6> JtJ = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> Jte = Eigen::Matrix<double, 6, 1>::Zero();
  double squared_error = 0;
  long count = 0;  // samples (pixels) used
  double noise = 0;
  double rmsError() const;
};
// The photometric error e = I - I*, J the N x 6 interaction (rows above).
using PhotometricNormalEquations = FeatureEquations;

// The desired image prepared once: its region, smoothed image, gradients and pixel coordinates, so that
// each servo iteration is a single pass over the current image that does not allocate.
class PhotometricReference {
 public:
  PhotometricReference() = default;
  // `desired` is CV_8U or CV_32F single channel, of the camera's image size; the camera's kind chooses the
  // parallel or perspective rows (x, y in metres or normalized). The feature has no distortion term: the
  // servo compares images taken through the same distortion, so it moves the error's zero only through the
  // interaction, which distortion bends by the k r^2, skew and spiral terms (docs/camera.md). Throws
  // semvs::Error on misuse (an invalid camera, or one of another image size, named).
  PhotometricReference(const cv::Mat& desired, const CameraModel& camera, const DepthPlane& plane,
                       const PhotometricOptions& options);

  // Fills `out` for the current image (same size and type rules as the desired). Does not allocate once
  // the first call has sized the internal buffers (the smoothing buffer, if smoothing is on).
  void accumulate(const cv::Mat& current, PhotometricNormalEquations* out) const;

  // J^T J of the desired gradients (constant); what accumulate() returns as JtJ for kDesired.
  const Eigen::Matrix<double, 6, 6>& desiredJtJ() const { return desired_JtJ_; }

  // Explicit path: the N x 6 interaction and the error e = I - I* over the same pixels, in the same order
  // (row-major over the region). For tests and comparisons; allocates.
  void interaction(const cv::Mat& current, vpMatrix* L, vpColVector* e) const;

  const PhotometricOptions& options() const { return options_; }
  const CameraModel& camera() const { return camera_; }
  const DepthPlane& plane() const { return plane_; }
  const cv::Rect& region() const { return region_; }
  const cv::Mat& desiredImage() const { return desired_; }  // CV_32F, smoothed if asked
  bool empty() const { return desired_.empty(); }
  // Whether accumulate() takes the 16-bit pass on an 8-bit frame (sixteen_bit_desired, kDesired, no mask,
  // and a desired image in range).
  bool sixteenBit() const { return !ref16_.empty(); }
  // For the 16-bit pass on `current` (CV_8U): bounds on how far its J^T e and e^T e can be from the float
  // pass's. Quantization: per pixel |d(g e)| <= |dg| |e| + |g| |de| + |dg| |de|, |dg| at most half the
  // row's step, |de| at most 1/256 (the desired image's rounding), weighted by each basis function's
  // |value| (1, |x|, |y|) and mapped through |C| (the plane's rows); e^T e by sum 2 |e| |de| + de^2.
  // Rounding: both passes sum a row of w terms of at most three roundings each in float, each sum within
  // gamma_(w+3) = n u / (1 - n u) (n = w + 3, u = 2^-24) of sum |term| whatever the order (Higham, "Accuracy
  // and Stability of Numerical Algorithms", chapters 3 and 4): that of both passes is added.
  void sixteenBitBound(const cv::Mat& current, Eigen::Matrix<double, 6, 1>* Jte, double* squared_error) const;

 private:
  const cv::Mat& prepare(const cv::Mat& current) const;
  void smooth(const cv::Mat& image, cv::Mat* tmp, cv::Mat* out) const;
  void accumulateDesiredGradient(const cv::Mat& cur, PhotometricNormalEquations* out) const;
  void accumulateParallelGeneric(const cv::Mat& cur, PhotometricNormalEquations* out) const;
  void accumulatePerspective(const cv::Mat& cur, PhotometricNormalEquations* out) const;
  void makeSixteenBitCopies();

  PhotometricOptions options_;
  CameraModel camera_;
  DepthPlane plane_;
  cv::Rect region_;
  cv::Mat desired_;              // CV_32F full image (smoothed)
  cv::Mat gx_, gy_;              // CV_32F over the region: desired gradient per unit x, y
  cv::Mat mask_;                 // CV_8U over the region, or empty
  std::vector<double> xs_, ys_;  // metric coordinates of the region's columns and rows
  std::vector<float> xs_f_;      // xs_ / xs_scale_ in single precision for the hot loop
  double xs_scale_ = 1;
  Eigen::Matrix<double, 6, 6> desired_JtJ_ = Eigen::Matrix<double, 6, 6>::Zero();
  // cv::GaussianBlur's kernel for a float image at smoothing_sigma, applied by separableSmooth (defocus.hpp)
  // into the buffers below: the same image, without cv::GaussianBlur's allocations on every call.
  std::vector<float> blur_kernel_;
  mutable cv::Mat smoothed_;   // buffer for the smoothed current image
  mutable cv::Mat blur_rows_;  // buffer for the smoothing's row pass
  mutable cv::Mat as_float_;   // buffer for a converted current image
  // The 16-bit copies (sixteen_bit_desired): the desired image over the region times 128, rounded; the
  // gradients per row in units of gx16_step_[i], gy16_step_[i].
  cv::Mat ref16_, gx16_, gy16_;
  std::vector<double> gx16_step_, gy16_step_;
  // One row's gradient of the generic pass (current or mean), in double as the moments take it.
  mutable std::vector<double> row_gx_, row_gy_;
  mutable std::vector<float> row_gx_f_, row_gy_f_;  // the same, for the single-precision rows
};

// ViSP's 7-tap derivative filter (vpImageFilter::derivativeFilterX/Y), grey levels per pixel, in double
// exactly as ViSP evaluates it.
double derivativeX(const cv::Mat& image, int row, int col);
double derivativeY(const cv::Mat& image, int row, int col);

}  // namespace semvs
