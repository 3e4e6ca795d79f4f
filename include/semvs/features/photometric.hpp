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

 private:
  const cv::Mat& prepare(const cv::Mat& current) const;
  void smooth(const cv::Mat& image, cv::Mat* tmp, cv::Mat* out) const;
  void accumulateDesiredGradient(const cv::Mat& cur, PhotometricNormalEquations* out) const;
  void accumulateParallelGeneric(const cv::Mat& cur, PhotometricNormalEquations* out) const;
  void accumulatePerspective(const cv::Mat& cur, PhotometricNormalEquations* out) const;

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
  // One row's gradient of the generic pass (current or mean), in double as the moments take it.
  mutable std::vector<double> row_gx_, row_gy_;
};

// ViSP's 7-tap derivative filter (vpImageFilter::derivativeFilterX/Y), grey levels per pixel, in double
// exactly as ViSP evaluates it.
double derivativeX(const cv::Mat& image, int row, int col);
double derivativeY(const cv::Mat& image, int row, int col);

}  // namespace semvs
