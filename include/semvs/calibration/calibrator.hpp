#pragma once
// Multi-image calibration of an SEM (Cui & Marchand, ICRA 2014; docs/references.md): a linear start (Zhang's
// method for the perspective model, the plane-to-image affine maps for the parallel one), then a
// Levenberg-Marquardt refinement of the intrinsics, the distortion and every view's pose at once with Ceres,
// using the analytic Jacobians of semvs/camera. Parameter standard deviations come from the covariance of the
// solution.
//
// Conventions (docs/calibration.md):
//   - cMo is the pose of the pattern frame o in the SEM frame c; poses are refined as cMo <- exp(dt, dtheta)
//   cMo.
//   - Parallel model: px, py in pixels per metre; u0, v0 are fixed at the image centre ((w-1)/2, (h-1)/2):
//     they cannot be told apart from a translation, and with distortion they only fix its centre, which the
//     views determine too weakly to be worth estimating. The depth cZ of a view is not observable: reported
//     0.
//   - Perspective model: px, py in pixels (focal length over pixel size), u0, v0 estimated.

#include "semvs/calibration/calibration_types.hpp"
#include "semvs/camera/distortion.hpp"
#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>

#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace semvs {

enum class RobustLoss { kNone, kHuber, kCauchy };
const char* toString(RobustLoss loss);
RobustLoss parseRobustLoss(const std::string& text);  // "none" | "huber" | "cauchy"

struct CalibrationOptions {
  CameraModelKind model = CameraModelKind::kParallel;
  DistortionModel distortion = DistortionModel::kNone;
  RobustLoss robust_loss = RobustLoss::kNone;
  double robust_loss_scale_px = 1.0;  // residual (pixels) where the robust loss starts to bend

  int max_iterations = 200;  // Levenberg-Marquardt iterations of the final refinement
  // Relative cost change at which Levenberg-Marquardt stops. At the noise floor a change of 1e-8 of the cost
  // moves a parameter by about 0.005 of its standard deviation; tighter values only let the solver creep
  // along the flat (quartic) tilt of frontal views for hundreds of iterations.
  double function_tolerance = 1e-8;
  double parameter_tolerance = 1e-10;
  double gradient_tolerance = 1e-12;
  bool compute_covariance = true;

  // Parallel model, tilt sign (docs/calibration.md, "the tilt ambiguity"): an orthographic view of a plane
  // is identical for cRo and its mirror D cRo D, D = diag(1, 1, -1). With approximate poses (e.g. from the
  // stage, one per view of the problem, unused views included), each view takes the branch nearer to its
  // approximate rotation. Without, the branches are chosen so that the viewing directions (the beam axis in
  // the pattern frame) lie on one side of their principal direction, that side being the one where
  // the in-plane part of the beam direction points along `tilt_direction_hint` (pattern frame); the default
  // (0, -1) is what positive stage tilts rx give with the frames of docs/frames.md.
  std::vector<vpHomogeneousMatrix> approximate_poses;
  Eigen::Vector2d tilt_direction_hint{0.0, -1.0};

  // Perspective model only: when Zhang's linear start is degenerate (e.g. all frontal views, or views of a
  // nearly parallel projection), start from this parallel solution instead of failing (model selection
  // uses this; a direct perspective calibration leaves it empty and stops with kDegenerateViews).
  bool allow_parallel_start = false;
  // A relative standard deviation of px or py above this means that the views do not determine them:
  // "degenerate views" (for the perspective model also a rank-deficient covariance; not with
  // allow_parallel_start, where model selection judges the fit). Checked only with compute_covariance.
  double degenerate_relative_std = 0.25;

  // A distortion term is reported significant when |value| > significance_z * std and it moves some image
  // point of the frame by more than significance_px.
  double significance_z = 3.0;
  double significance_px = 0.05;

  // Called with progress lines (solver iterations); may be empty.
  std::function<void(const std::string&)> progress;

  // Throws semvs::Error naming the bad field.
  void validate() const;
};

// What ended a calibration. Degenerate data and a failed solver are results, not exceptions: calibrate()
// throws only for invalid input (a malformed problem or options).
enum class CalibrationStop {
  kConverged,         // the solver converged
  kNotConverged,      // the solver stopped on its iteration budget: usable, its rms says how well it fits
  kDegenerateViews,   // the views do not determine the model (px, py or the linear start)
  kRefinementFailed,  // the solver failed (non-finite cost)
};
const char* toString(CalibrationStop stop);

struct CalibrationSummary {
  CalibrationStop stop_reason = CalibrationStop::kConverged;
  std::string stop_message;    // one line: why, and for a failure what to change
  std::string linear_start;    // how the start was obtained (and what it found)
  int iterations = 0;          // Levenberg-Marquardt iterations (successful and not)
  double initial_cost = 0;     // 0.5 * sum of squared residuals (pixels^2) at the linear start
  double final_cost = 0;       // same at the solution
  std::string termination;     // why the solver stopped (Ceres' message)
  bool converged = false;      // Ceres reported CONVERGENCE
  double solve_seconds = 0;    // linear start + refinement + covariance
  bool covariance_ok = false;  // the covariance could be computed (the problem is not rank deficient)
  std::string covariance_message;
  std::vector<std::string> notes;  // tilt-branch choices, fixed parameters, ...
};

// One estimated scalar with its standard deviation (same unit), from the covariance scaled by the
// residual variance. std is +inf when the covariance is rank deficient.
struct ParameterEstimate {
  std::string name;  // "px", "py", "u0", "v0", "k", "skew", "s1", "s2"
  double value = 0;
  double std = 0;
  bool significant = true;  // for distortion terms: the significance rule of CalibrationOptions
};

struct ViewResult {
  std::string name;
  bool used = false;
  std::string reason;       // why not used
  vpHomogeneousMatrix cMo;  // pattern in camera
  double rms_px = 0;
  std::vector<Eigen::Vector2d> points;     // observed, pixels
  std::vector<Eigen::Vector2d> residuals;  // observed - predicted, pixels
  // Standard deviations of the pose in the tangent space of the left perturbation: (tx, ty, tz) metres and
  // (theta_x, theta_y, theta_z) radians about the camera axes. For the parallel model tz is not estimated
  // (0).
  Eigen::Matrix<double, 6, 1> pose_std = Eigen::Matrix<double, 6, 1>::Zero();
};

struct CalibrationResult {
  CameraModelKind model = CameraModelKind::kParallel;
  DistortionModel distortion_model = DistortionModel::kNone;
  unsigned width = 0, height = 0;
  double px = 0, py = 0, u0 = 0, v0 = 0;  // parallel: pixels per metre; perspective: pixels
  Distortion distortion;
  double rms_px = 0;         // over all used views' points, sqrt(mean(|residual|^2)) per point
  int num_observations = 0;  // scalar residuals (2 per point)
  int num_parameters = 0;    // estimated scalars (tangent-space dimensions)
  std::vector<ParameterEstimate> intrinsics;        // estimated intrinsics only
  std::vector<ParameterEstimate> distortion_terms;  // estimated distortion terms only
  std::vector<ViewResult> views;                    // same order as the problem's views
  CalibrationSummary summary;

  // The result can be used: converged, or stopped on the budget. Otherwise its fields are not a camera.
  bool ok() const;
  // One line: "converged: parallel, rms 0.151 px over 12 views (27 iterations)" or the failure's message.
  std::string brief() const;

  ParallelProjection parallel() const;        // throws semvs::Error if the model is perspective
  PerspectiveProjection perspective() const;  // throws semvs::Error if the model is parallel
  const ParameterEstimate* find(const std::string& name) const;  // intrinsic or distortion term, or null
  // Relative standard deviation std/|value| of an estimated intrinsic; +inf if not estimated.
  double relativeStd(const std::string& name) const;
  // Sum of squared residuals, pixels^2.
  double sumSquaredResiduals() const;
};

// Calibrates the problem's used views. Throws semvs::Error on invalid input (fewer than 3 usable views
// included); degenerate views and a failed refinement are the result's stop_reason (ok() false).
CalibrationResult calibrate(const CalibrationProblem& problem, const CalibrationOptions& options);

// Predicted pixel of an object point in a view of a calibration result.
Eigen::Vector2d reproject(const CalibrationResult& result, const vpHomogeneousMatrix& cMo,
                          const Eigen::Vector3d& oX);

}  // namespace semvs
