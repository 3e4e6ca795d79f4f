#pragma once
// Defocus-aware template tracking in the SEM (Cui & Marchand, "Visual tracking and pose estimation in SEM";
// docs/tracking.md). A template taken from the first frame is registered in each new frame under the warp
//   w(x, p) = s R(theta) x + c0 + t,   p = (theta, tx, ty[, s]),  R = [[cos, -sin], [sin, cos]],
// pixels with u right and v down, x relative to the template centre c0 in the first frame (s = 1 unless
// estimate_scale). The relative defocus between template and frame is a parameter of the same minimisation:
// the frame is modelled as the template convolved with a Gaussian of signed variance v (px^2); v > 0 blurs
// the template (frame blurrier), v < 0 blurs the frame (frame sharper than the template). By the heat
// equation dI/d(sigma^2) = 1/2 lap(I), i.e. dI/dsigma = sigma lap(I): the variance is the parameter solved
// for (its derivative does not vanish at zero blur), and sigma_px = sign(v) sqrt(|v|) is reported:
//   sigma_px > 0 frame blurrier than the template, < 0 sharper, |sigma_px| = sqrt(|sigma_f^2 - sigma_t^2|).
// Inverse compositional Gauss-Newton (Baker & Matthews, "Lucas-Kanade 20 years on") on a coarse-to-fine
// pyramid (2x2 binning), Huber or Tukey weights scaled by the MAD of the residuals, covariance from the noise
// estimated on the residuals, and loss detection (residual against the frames' noise, degenerate Hessian,
// template leaving the image). Buffers are kept and reused between frames (that no frame after the first
// allocates is intended, not yet checked by a test).

#include <visp3/core/vpImage.h>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include <memory>
#include <string>
#include <vector>

namespace semvs {

enum class TrackerLoss { kNone, kHuber, kTukey };

struct TemplateTrackerOptions {
  int pyramid_levels = 3;        // 1 = full resolution only; reduced so the coarsest template keeps 16 px
  int max_iterations = 30;       // Gauss-Newton steps per level
  double convergence_px = 0.01;  // a step moving every template corner less than this (level pixels) ends it
  bool estimate_scale = false;   // isotropic scale s (off: s = 1)
  bool estimate_blur = true;     // the signed relative variance v (off: v = 0, plain SSD)
  // The finest pyramid level v is solved at (held below it; the coarsest level if there are fewer): at
  // full resolution the noise of a fast scan swamps the texture's Laplacian, which carries v. With v
  // solved above level 0, sigma_std_px and the covariance's v row come from no full-resolution fit: 0.
  int blur_level = 0;
  double max_blur_sigma = 8;          // px, bound on |sigma_px|
  double relinearize_variance = 0.5;  // px^2: re-blur when v moved this far (or 25 %) from the blur in use
  TrackerLoss robust = TrackerLoss::kHuber;
  double huber_k = 1.345;  // in units of the residuals' robust std (MAD)
  double tukey_c = 4.685;
  double search_margin_px = 48;  // how far beyond the prediction the frame region reaches, full-res px
  bool predict_motion = true;    // constant-velocity prediction of (theta, t) from the last two frames
  // Lost when the residuals' robust std exceeds both max_residual_ratio x the noise expected at a perfect
  // match and max_residual_contrast x the template's grey-level std (a rigid warp of a real scene leaves
  // residual that is no loss: perspective, lighting).
  double max_residual_ratio = 3;
  double max_residual_contrast = 0.35;
  double min_visible_fraction = 0.8;  // lost when less of the template than this lies inside the frame
  double min_information =
      1e-6;               // degenerate when the smallest eigenvalue of the normalised Hessian is below
  void validate() const;  // throws semvs::Error naming the bad field
};

enum class TrackStatus {
  kTracked,       // converged, residual consistent with the noise
  kNotConverged,  // max_iterations reached at the finest level, residual still consistent
  kLost,          // residual far above the noise: the template is not where the tracker put it
  kDegenerate,    // the template's Hessian is (nearly) singular: no texture along some parameter
  kLeftImage,     // too little of the template inside the frame
};
const char* toString(TrackStatus status);

struct TemplateWarp {
  double theta = 0;       // radians
  double tx = 0, ty = 0;  // pixels
  double scale = 1;
  // The frame pixel of template point x (relative to the centre c0).
  Eigen::Vector2d map(const Eigen::Vector2d& c0, const Eigen::Vector2d& x) const;
};

struct TrackResult {
  // Parameter order of `covariance`: theta (rad), tx, ty (px), log scale, signed variance v (px^2); rows and
  // columns of parameters not estimated are zero.
  enum { kTheta = 0, kTx = 1, kTy = 2, kLogScale = 3, kVariance = 4 };
  TrackStatus status = TrackStatus::kLost;
  TemplateWarp warp;
  double sigma_px = 0;      // signed relative blur (see the header comment)
  double variance_px2 = 0;  // v = sign(sigma) sigma^2
  double sigma_std_px = 0;  // std of sigma_px from the covariance (delta method, bounded near 0)
  Eigen::Matrix<double, 5, 5> covariance = Eigen::Matrix<double, 5, 5>::Zero();
  int iterations = 0;       // Gauss-Newton steps over all levels
  int fine_iterations = 0;  // at full resolution
  double residual_std = 0;  // robust std (1.4826 MAD) of the final full-resolution residuals, grey levels
  double residual_rms = 0;  // weighted rms of the same residuals
  double noise_std = 0;     // std the residuals would have at a perfect match (frame and template noise)
  double visible_fraction = 0;
  double information = 0;  // smallest eigenvalue of the normalised Hessian (1 = orthogonal parameters)
  double confidence = 0;   // 1 at residual = noise, 0 at the loss threshold, times visible_fraction
  bool ok() const { return status == TrackStatus::kTracked || status == TrackStatus::kNotConverged; }
  std::string summary() const;
};

class TemplateTracker {
 public:
  explicit TemplateTracker(const TemplateTrackerOptions& options = {});
  ~TemplateTracker();
  TemplateTracker(TemplateTracker&&) noexcept;
  TemplateTracker& operator=(TemplateTracker&&) noexcept;

  // Takes the template: the pixels of `rect` in `image` (CV_8U or CV_32F, one channel). The warp starts at
  // identity and v at 0. Throws semvs::Error if the rectangle is not 2 px inside the image or under 8x8 px.
  void initialize(const cv::Mat& image, const cv::Rect& rect);
  void initialize(const vpImage<unsigned char>& image, const cv::Rect& rect);
  bool initialized() const;

  // Registers the template in `image` (same type and size as the first). On a lost frame the estimate is
  // returned but the tracker keeps its last good state for the next prediction.
  TrackResult track(const cv::Mat& image);
  TrackResult track(const vpImage<unsigned char>& image);

  // Sets the starting point of the next track() (e.g. from a detector) and forgets the velocity.
  void reset(const TemplateWarp& warp, double sigma_px = 0);

  const TemplateTrackerOptions& options() const;
  const cv::Rect& templateRect() const;
  Eigen::Vector2d templateCentre() const;  // c0, first-frame pixels
  int pyramidLevels() const;               // levels actually used
  int templatePointCount() const;          // full-resolution points

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;  // freed also when the constructor throws (validate())
};

// The exact model residual at full resolution (no linearisation, no pyramid), for tests and diagnostics:
//   r(x) = B_a(I)(w(x, p)) - B_b(T)(x),  a = max(-sigma, 0)^2, b = max(sigma, 0)^2 (variances, px^2),
// over the pixels of `rect` in `first` (the template), B_v the tracker's Gaussian of variance v, bilinear
// sampling of the frame `frame`. `jacobian` (if not null) gets d r / d(theta, tx, ty, sigma) analytically:
// the frame gradient through dw/dp, and dr/dsigma = -|sigma| lap(B(.)) from dI/dsigma = sigma lap(I).
// Points whose warp leaves the frame get r = 0 and a zero row.
void templateResidual(const cv::Mat& first, const cv::Rect& rect, const cv::Mat& frame,
                      const TemplateWarp& warp, double sigma_px, Eigen::VectorXd* residual,
                      Eigen::MatrixXd* jacobian = nullptr);

// The tracker's Gaussian blur of variance v (px^2; v <= 0 copies): a 3-tap kernel of exact variance below
// 0.5 px^2, the sampled Gaussian above. CV_32F in and out, reflected borders; tmp and out are reused.
void blurVariance(const cv::Mat& image, double variance, cv::Mat* tmp, cv::Mat* out);

}  // namespace semvs
