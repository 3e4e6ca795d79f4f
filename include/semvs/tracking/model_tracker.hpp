#pragma once
// CAD-model edge tracking with one or several cameras (Yesin and Nelson, "A CAD model based tracking system
// for visually guided microassembly"): each cycle projects the model at the last pose into every view,
// keeps the visible edges (back-face culling, then a depth test against the other visible faces), samples
// control points along them every few pixels, searches along each point's normal for the image edge, and
// fits the pose to all views at once by robust (Tukey) IRLS Gauss-Newton on SE(3) with the projections'
// analytic Jacobians. The same Jacobian maps the residual noise to the predicted pose covariance and gives
// the resolvability of the views (singular values and directions of its translation and rotation parts).
//
// Frames: w is the common frame (the world, or one camera's frame), o the model's frame; each camera c has
// its pose cMw. The tracked pose is wMo; its covariance is on a left perturbation wMo <- exp([t, theta u])
// wMo, t in metres and theta u in radians, both in w.

#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"
#include "semvs/tracking/cao_model.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include <string>
#include <variant>
#include <vector>

namespace semvs {

using TrackingCameraModel = std::variant<PerspectiveProjection, ParallelProjection>;

struct TrackingCamera {
  TrackingCameraModel model;
  vpHomogeneousMatrix cMw;  // the common frame w in this camera
};

struct ModelTrackerOptions {
  double sample_step_px = 7;   // spacing of the control points along a projected edge
  int search_range_px = 10;    // the search runs from -range to +range pixels along the normal
  int mask_half_width_px = 2;  // the profile is averaged over 2 h + 1 lines parallel to the search
  double min_gradient = 8;     // grey levels per pixel along the normal for an edge to count
  // With the previous cycle's result, an edge must keep its polarity and its contrast within this fraction
  // of the one found there (ViSP's mu1 = mu2 = 0.5 of the moving edges).
  double contrast_tolerance = 0.5;
  // Among the candidates within that tolerance, take the one whose contrast is nearest the previous one
  // (ViSP's vpMeSite::track) instead of the strongest. Off by default: on the simulated SEM trajectory it
  // leaves one frame of 40 not converged in 30 iterations.
  bool prefer_similar_contrast = false;
  double corner_margin_px = 4;  // no control point this close to an edge's ends (corners are ambiguous)
  // Face visibility with hysteresis (ViSP's angle_appear / angle_disappear): a face seen in the previous
  // cycle stays visible while its normal is within face_angle_deg of the line of sight, one not seen there
  // becomes visible only within face_appear_deg, so that a face near the limit does not flicker in and out
  // from cycle to cycle. Without a previous result every face within face_angle_deg is visible (unlike
  // ViSP, which starts from its appear angle: the first cycle uses all the edges it can). The default
  // appear angle equals the disappear angle (no hysteresis): ViSP's 65 deg would keep a face that turns
  // from 78 to 72 deg out of the simulated SEM trajectory, whose scatter test then fails on ry.
  double face_angle_deg = 75;      // the disappear angle
  double face_appear_deg = 75;     // the appear angle, <= face_angle_deg (ViSP's cube.xml: 65)
  double near_clipping_m = 1e-6;   // perspective views: points nearer than this are not used
  int max_iterations = 30;         // Gauss-Newton iterations per cycle
  double convergence_step = 1e-6;  // stop when |(dt / model radius, d theta [rad])| is below
  double tukey_c = 4.6851;         // Tukey's constant, in robust scales (95 % efficiency)
  double min_scale_px = 0.25;      // floor of the robust scale, so a perfect fit does not reject all
  int min_control_points = 12;     // fewer matched points than this: the cycle fails
  // Throws semvs::Error naming the first option out of range.
  void validate() const;
};

struct ModelControlPoint {
  int edge = -1;                        // index into CaoModel::edges
  Eigen::Vector3d oX{0, 0, 0};          // the point on the edge, object frame
  Eigen::Vector3d oDirection{0, 0, 0};  // the edge's unit direction, object frame
  Eigen::Vector2d uv{0, 0};             // its projection at the prior pose, pixels
  Eigen::Vector2d normal{0, 0};         // unit normal of the projected edge there
  bool matched = false;                 // an image edge was found along the normal
  Eigen::Vector2d measured{0, 0};       // the image edge point found (sub-pixel), pixels
  double offset_px = 0;                 // its distance from uv along the normal
  double gradient = 0;                  // signed gradient there, grey levels per pixel
  double reference_gradient = 0;        // the previous cycle's, nearest on this edge (0: none)
  double residual_px = 0;               // distance of the found edge to the projected model edge, final pose
  double weight = 0;                    // final robust weight (0: rejected)
};

struct ModelViewTrack {
  std::vector<ModelControlPoint> points;  // every visible control point of this view
  std::vector<bool> visible_faces;        // per CaoModel face, at the prior pose (the next cycle's history)
  int visible_edges = 0;
  int matched = 0;
  double residual_rms_px = 0;  // weighted, over the matched points
};

enum class ModelTrackStatus { kOk, kTooFewPoints, kNotConverged, kDegenerate };
const char* toString(ModelTrackStatus status);

// Singular values and directions of the weighted Jacobian's translation and rotation columns: how many
// pixels the residuals change per metre (per radian) along each direction of w.
struct Resolvability {
  Eigen::Vector3d translation_singular_values{0, 0, 0};              // px per metre, descending
  Eigen::Matrix3d translation_directions = Eigen::Matrix3d::Zero();  // columns, in w
  Eigen::Vector3d rotation_singular_values{0, 0, 0};                 // px per radian, descending
  Eigen::Matrix3d rotation_directions = Eigen::Matrix3d::Zero();
  // The 6-DoF direction (t / model radius, theta u) that the views resolve least, and its predicted 1 sigma
  // in those units.
  Eigen::Matrix<double, 6, 1> weakest_direction = Eigen::Matrix<double, 6, 1>::Zero();
  double weakest_sigma = 0;
};

struct ModelTrackResult {
  ModelTrackStatus status = ModelTrackStatus::kTooFewPoints;
  vpHomogeneousMatrix wMo;  // the prior when the cycle failed
  std::vector<ModelViewTrack> views;
  int iterations = 0;
  int matched = 0;             // over all views
  double residual_rms_px = 0;  // weighted, over all views
  double noise_sigma_px = 0;   // residual noise estimate, sum w r^2 / (sum w - 6)
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();  // (t, theta u) in w
  Resolvability resolvability;
  bool ok() const { return status == ModelTrackStatus::kOk; }
  // "ok: 412 points, 7 iterations, rms 0.31 px, 1 sigma t 1.2e-06 m, r 0.004 deg"
  std::string summary() const;
};

class ModelTracker {
 public:
  // Throws semvs::Error for no camera or invalid options.
  ModelTracker(CaoModel model, std::vector<TrackingCamera> cameras, ModelTrackerOptions options = {});

  const CaoModel& model() const { return model_; }
  const std::vector<TrackingCamera>& cameras() const { return cameras_; }
  const ModelTrackerOptions& options() const { return options_; }

  // One tracking cycle: images[i] is camera i's 8-bit grey frame. With the previous cycle's result, each
  // edge point must keep the polarity and contrast seen there (options().contrast_tolerance). Throws
  // semvs::Error for a wrong number or type of images.
  ModelTrackResult track(const std::vector<cv::Mat>& images, const vpHomogeneousMatrix& wMo_prior,
                         const ModelTrackResult* previous = nullptr) const;

  // The control points camera `view` sees at pose wMo (visibility and sampling only, no image needed).
  // was_visible: the faces visible in the previous cycle (null, or not one entry per face: no history,
  // every face within face_angle_deg is visible); visible_faces, when not null, receives the faces found
  // visible.
  std::vector<ModelControlPoint> visibleControlPoints(int view, const vpHomogeneousMatrix& wMo, int width,
                                                      int height,
                                                      const std::vector<bool>* was_visible = nullptr,
                                                      std::vector<bool>* visible_faces = nullptr) const;

 private:
  CaoModel model_;
  std::vector<TrackingCamera> cameras_;
  ModelTrackerOptions options_;
};

// Pixel coordinates of cX under either model, with d(u,v)/d(t, theta u) for a left perturbation of the
// camera's pose of the object (camera/parallel_projection.hpp's convention) when dPose is not null.
Eigen::Vector2d projectPoint(const TrackingCameraModel& model, const Eigen::Vector3d& cX,
                             Eigen::Matrix<double, 2, 6>* dPose = nullptr);

// The left perturbation (t, theta u) in w that takes wMo_b to wMo_a, wMo_a = exp([t, theta u]) wMo_b: the
// coordinates of ModelTrackResult::covariance, for comparing a tracked pose with the truth.
Eigen::Matrix<double, 6, 1> poseDifference(const vpHomogeneousMatrix& wMo_a,
                                           const vpHomogeneousMatrix& wMo_b);

}  // namespace semvs
