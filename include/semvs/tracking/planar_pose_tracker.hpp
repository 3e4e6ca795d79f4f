#pragma once
// 6-DoF tracking of a planar sample in the SEM without moving the stage (docs/tracking.md, "6-DoF tracking of
// a planar sample"; Cui & Marchand, "Visual tracking and pose estimation in SEM", list it as future work).
//
// Under parallel projection the image of a plane is an affine image of its texture, so a frame tells the
// sample's x, y, rz and, once the sample is tilted, rx and ry (a tilt change stretches or shears the image by
// the sine of the tilt); depth moves nothing and comes from the particle filter (setDepth). Each frame:
//  1. the template tracker (template_tracker.hpp) registers the template rigidly, which moves the last pose
//     in x, y, rz by what the rigid warp moved (the wide convergence of its pyramid);
//  2. Gauss-Newton on the photometric feature the servo uses (features/photometric.hpp, Collewet and
//     Marchand): the frame is resampled into the first frame's geometry through the current pose, so that
//     e = W - I* with the first frame's interaction (constant: inverse compositional), and the camera
//     displacement d that cancels e updates the pose, cMo <- cMo oMc* exp(d) c*Mo. The rotations turn about
//     the sample point on the optical axis of c*, where they are least coupled to the translations.
// No relative blur is modelled: the focus is taken as constant. (The template tracker's own blur reads the
// shear of a moving sample as blur, 3 px at 20 um/s, and a blur parameter in this fit made it unstable.)
// An SEM scans line by line while the sample moves: each line is resampled where the sample was when it
// was scanned (the pose is the one of the middle of the scan). At a tilt of 5 deg the shear a translation
// gives the scan and a change of ry are the same image, and so are the stretch and rx for a motion along y:
// at 1000x a velocity error of 1 um/s reads as 1.7 deg. So each frame is solved twice:
//  - at once, for x, y, rz and the velocity during the scan, the tilts held at their prediction (the
//    provisional result, from track());
//  - `smoother_lag` frames later, for x, y, rx, ry, rz with the velocity of the sample's positions over
//    the frames on both sides (five positions, which are known to nanometres, fitted as the steps of a
//    stage commanded once a frame, or as a cubic: `velocity_per_frame`), the final
//    result (popFinal()). Where that velocity and the one of the frame's own shear disagree by more than
//    `velocity_step` (the velocity stepped, the positions' fit cannot follow), a one-sided set of
//    positions is taken, and if none agrees the frame's own velocity, its tilts held.
// The first frame is taken with the sample at rest.

#include "semvs/camera/camera_model.hpp"
#include "semvs/tracking/template_tracker.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include <memory>
#include <string>

namespace semvs {

struct PlanarPoseTrackerOptions {
  TemplateTrackerOptions rigid;  // the first step (and the relative blur)
  int max_iterations = 20;       // Gauss-Newton steps per solve
  double convergence_px = 1e-3;  // a step moving every template corner less than this ends them
  // Gaussian smoothing (px) of the reference and of the frame: the photometric error's domain and its
  // sensitivity to the scan noise.
  double smoothing_sigma = 1.0;
  bool scan_motion = true;      // resample each line at the sample's pose when it was scanned
  int smoother_lag = 2;         // frames between a frame and its final result (0: positions before it only)
  double velocity_step = 2e-6;  // m/s: the positions' velocity against the frame's own (see above)
  // The stage's velocity is constant from one frame's scan start to the next's: one command a frame, as
  // MovingSampleMicroscope (devices/sample_motion.hpp) and a servo give it. The positions' velocity is then
  // fitted as such steps (a quadratic in time through them, the reference frame at rest) instead of as the
  // slope of a smooth path (false: a cubic through the positions), whose curvature bias reads as a tilt:
  // on a 20 um/s sine in x at 5 deg tilt, ry 0.32 deg RMS with the cubic, 0.15 deg with the steps.
  bool velocity_per_frame = true;
  // With velocity_per_frame: the stage's linear acceleration limit (StageLimits::max_linear_acceleration),
  // m/s^2, at which each step ramps (tracking/positions_velocity.hpp); 0: the steps are instantaneous.
  double max_acceleration = 0;
  // A step larger than this (px at a template corner) is a divergence: the frame is lost.
  double max_step_px = 20;
  // Lost when the residual exceeds this times the running mean of the converged frames' residuals (the
  // noise's level: a frame tracked right leaves the noise, within 1 % here). sqrt(2): the misfit is as large
  // as the noise. (At 2, a frame 0.84 um off after a reversal in y, residual 1.54 times the level, was
  // reported tracked.)
  double max_residual_ratio = 1.4;
  // Below this tilt of the sample (from the pose given to initialize()) rx and ry do not show: they are
  // held at the first frame's (tilts_held), x, y, rz solved alone. At 0 the fit is singular in them.
  double min_tilt_deg = 1;
  void validate() const;  // throws semvs::Error naming the bad field
};

struct PlanarPoseResult {
  // DoF order of `covariance`: x, y, z (m), rx, ry, rz (rad), the twist of the sample's pose at the first
  // camera's optical axis; the z entry is the depth given to setDepth() (zero when none was given). Rows
  // of parameters held (the provisional tilts) are zero.
  int frame = 0;  // 1 for the first frame after the reference
  bool final = false;
  TrackStatus status = TrackStatus::kLost;
  vpHomogeneousMatrix cMo;  // the sample in the SEM frame, at the middle of the frame's scan
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  // of the template centre's sample point, m/s
  bool velocity_from_positions = false;  // final: the positions' velocity (else the frame's own shear)
  bool tilts_held =
      true;            // rx, ry are the prediction's, not solved (provisional, too little tilt, no velocity)
  TrackResult rigid;   // what the template tracker found
  int iterations = 0;  // Gauss-Newton steps
  double residual_rms = 0;   // grey levels, final photometric error
  bool depth_given = false;  // z is the one of setDepth() (else the first frame's)
  bool ok() const { return status == TrackStatus::kTracked || status == TrackStatus::kNotConverged; }
  std::string summary() const;
};

class PlanarPoseTracker {
 public:
  // camera: the SEM's parallel camera, of the frames' size.
  explicit PlanarPoseTracker(const CameraModel& camera, const PlanarPoseTrackerOptions& options = {});
  ~PlanarPoseTracker();
  PlanarPoseTracker(PlanarPoseTracker&&) noexcept;
  PlanarPoseTracker& operator=(PlanarPoseTracker&&) noexcept;

  // The first frame (CV_8U, the camera's size, the sample at rest), its scan times, the template's
  // rectangle, and the sample's pose cMo in it (a lab knows it from the stage: its tilt is what makes rx and
  // ry visible). Throws semvs::Error on a frame of another size, a plane seen edge-on, or a rectangle the
  // template tracker refuses.
  void initialize(const cv::Mat& first, double scan_start, double timestamp, const cv::Rect& rect,
                  const vpHomogeneousMatrix& cMo);

  // scan_start, timestamp: the frame's scan times (Frame::scan_start, Frame::timestamp), seconds; the scan's
  // middle must come after the last frame's (else semvs::Error). Returns the provisional result of this frame
  // (its tilts held at their prediction). Until one frame has converged, a frame is kept only if the fit
  // converged.
  PlanarPoseResult track(const cv::Mat& frame, double scan_start, double timestamp);
  // The next final result, in frame order (smoother_lag frames behind track(); all of them after finish()).
  bool popFinal(PlanarPoseResult* out);
  // No more frames: the frames still waiting for later positions are solved with those there are.
  void finish();

  // The depth of the sample at the template centre along the optical axis (metres, the z of that point in
  // the SEM frame), e.g. the particle filter's: the pose's z follows it from the next track() on, and its
  // variance is the covariance's z entry. Parallel projection cannot see z: the images never move it.
  void setDepth(double z, double z_std);

  const PlanarPoseTrackerOptions& options() const;
  const TemplateTracker& rigidTracker() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace semvs
