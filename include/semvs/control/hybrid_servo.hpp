#pragma once
// The hybrid 6-DoF positioning loop of Cui & Marchand (docs/references.md) on the device interfaces: the SEM
// is fixed, the sample rides on the stage, and the image alone brings the sample to the pose where the
// desired image was taken.
//
//   photometric feature (5 DoF: vx, vy, wx, wy, wz of the sample in the SEM frame)
//   + depth from sharpness with a focus wobble (vz; the wobble resolves the side of focus)
//   -> sample twist u in c -> stage command xi = (cV_F FJ(q))^-1 u -> saturation, limits -> setVelocity
//   (or, for a stage that takes only pose targets, move() to the pose xi reaches in one period).
//
// In three parts (docs/servo.md, "A loop in three parts"): the features (features/photometric_feature.hpp,
// features/depth_feature.hpp) turn a frame into normal equations, the law (control/hybrid_law.hpp) turns
// those into the stage twist, and this class is the loop around them: it acquires, checks faults and frames,
// applies the speed and workspace limits (devices/stage_prediction.hpp), sends, decides when to stop and
// reports.
//
// Phases (docs/servo.md): a look-and-move coarse registration (rotation search + phase correlation) for
// starts far outside the photometric basin, then Levenberg-Marquardt photometric servoing coarse-to-fine
// over an image pyramid (heavily smoothed small images first, the full noisy image last).
// Every device call's Status is checked; any failure, a blank or saturated frame, or a divergence stops
// the stage in the same iteration and is reported.

#include "semvs/control/coarse_registration.hpp"
#include "semvs/control/eye_to_hand.hpp"
#include "semvs/control/hybrid_law.hpp"
#include "semvs/control/levenberg_marquardt_law.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/microscope.hpp"
#include "semvs/devices/stage.hpp"
#include "semvs/features/defocus.hpp"
#include "semvs/features/depth_feature.hpp"
#include "semvs/features/photometric.hpp"
#include "semvs/features/photometric_feature.hpp"

#include <array>
#include <functional>
#include <string>
#include <vector>

namespace semvs {

enum class ServoLaw {
  kHybrid,           // photometric for 5 DoF, depth from sharpness (focus wobble)
  kPhotometricOnly,  // the photometric law alone: vz stays 0 (depth is not observed)
};

enum class StopReason {
  kConverged,
  kIterationBudget,
  kDiverged,
  kLostTexture,   // blank or saturated frame
  kFrameFailure,  // acquire() failed (timeout, communication)
  kStageFault,    // a stage command or query failed
  kStageLimit,    // the next command would leave the stage's limits
  kNumericalFailure,
  kRegistrationFailed,
  kStopped,  // stopped on request: a stage command or a frame answered StatusCode::kStopped (docs/stage.md)
};
const char* toString(StopReason reason);

// One rung of the coarse-to-fine ladder.
struct PyramidStage {
  int level = 0;               // image pyramid level (cv::pyrDown this many times)
  double smoothing_sigma = 0;  // extra Gaussian smoothing at that level, pixels of the level
  GradientSource gradient = GradientSource::kDesired;
  // DoFs of the sample twist in the SEM frame the photometric law drives here (vx, vy, vz, wx, wy, wz).
  std::array<bool, 6> dofs{true, true, false, true, true, true};
  double exit_translation_px = 0.3;  // leave for the next rung when the step is below this (level pixels)
  double exit_rotation_deg = 0.02;   // ... and the in-plane rotation step below this
  int max_iterations = 40;           // at most this many iterations on this rung
};

// level 2 (smoothed 1 px, mean gradient, vx vy wz, at most 30 iterations), level 1 (smoothed 1 px, mean
// gradient, 5 DoF, 40), level 0 (no smoothing, desired gradient: constant J^T J, 5 DoF, until convergence).
std::vector<PyramidStage> defaultPyramid();

struct HybridServoOptions {
  ServoLaw law = ServoLaw::kHybrid;
  int max_iterations = 300;  // closed-loop iterations (frames), the look-and-move steps included

  // Coarse registration (look-and-move with Stage::move) before the closed loop.
  bool coarse_registration = true;
  CoarseRegistrationOptions registration;
  int max_registration_moves = 4;
  double registration_done_px = 2.0;  // stop moving when the estimated shift is below this (level 0)
  double registration_done_deg = 0.2;
  double min_registration_response = 0.15;  // a weaker correlation peak means "no match": stop
  // Registration confidence (docs/servo.md, "Registration confidence"): a match is trusted only with a
  // peak-to-sidelobe ratio of at least min_registration_psr, a second peak below max_registration_second_peak
  // times the first, and, after a move, an estimate that agrees with it (the residual below
  // registration_agreement times the move plus registration_agreement_px, registration_agreement_deg).
  // Otherwise the run stops as kRegistrationFailed before any further move. The thresholds come from the
  // measured distributions (tests/control/registration_confidence_slow_test.cpp): true matches at 1000x on
  // the bank's textures 21 .. 67, views 25 .. 40 um outside the 5000x field 4.8 .. 7.1; 14 is twice the false
  // ones' largest and two thirds of the true ones' smallest. Second peak: true at most 0.54, a grating 0.997.
  double min_registration_psr = 14;
  double max_registration_second_peak = 0.9;
  double registration_agreement = 0.25;
  double registration_agreement_px = 6.0;
  double registration_agreement_deg = 0.5;

  // Coarse to fine (defaultPyramid(): 3 DoF on the smoothed quarter image, then all 5 at half and full size).
  std::vector<PyramidStage> pyramid = defaultPyramid();
  LevenbergMarquardtOptions lm;
  double photometric_gain = 0.5;  // fraction of the LM step commanded per cycle (lambda = gain / T)

  // Depth (hybrid law).
  double depth_gain = 0.4;          // fraction of the focus-error difference corrected per wobble pair
  double depth_gain_fine = 0.15;    // the same on the finest rung, where f^'s noise (~0.5 um) dominates
  double depth_gain_settle = 0.06;  // ... once the running mean of the depth error is within settle_band:
  double settle_band = 1e-6;        // the loop then averages f^ over more pairs (out of focus it is noisier)
  // Weight of the newest f^ in the running mean used for convergence; 0 (the default): set from the
  // measured frame-to-frame noise of f^ so that the mean's std is converge_depth / converge_k (kept in
  // [depth_min_filter, 1]; docs/servo.md, "Stop rules from the measured uncertainty").
  double depth_filter = 0;
  double depth_min_filter = 0.04;
  // Where depth_min_filter would hold the running mean's steady std (errorStd sqrt(weight)) above
  // max_depth_mean_std, the weight's floor is lowered to what brings it there, down to depth_least_filter.
  // Beyond that the depth does not converge: on the bank's sparse texture one pair scatters by 4.5 um, and
  // at 0.04 the mean's 0.9 um std let 16 of 20 starts stop as converged 1.1 to 3.4 um off (docs/servo.md).
  double max_depth_mean_std = 0.5e-6;
  double depth_least_filter = 0.005;
  double wobble = 8e-6;  // metres of working distance either side of W (<= DOF / 4)
  // Far from the desired depth the precise estimate (slope from the desired pair) saturates; a second
  // one on the frame binned 2^depth_far_level and smoothed, with each pair's own slope, stays monotonic.
  // It takes over when it says the depth error exceeds far_switch (docs/servo.md).
  int depth_far_level = 2;
  double depth_far_smoothing = 1.0;  // pixels of that level
  double far_switch = 16e-6;         // metres
  double far_switch_k = 4;           // ... or this many far-estimate pair std at the goal, if larger
  int depth_level = 1;  // sharpness measured on the frame binned 2^level x 2^level (noise averaging)
  // true: setDesired picks the level (0 .. depth_far_level, at most 2) whose f^ is least noisy on this
  // sample: the desired frames' scatter of G over the measured response (DesiredView::levels); only levels
  // whose response is measured count. If none is, depth_level with the model's slope, as before.
  bool adapt_depth_level = true;
  // acquireDesired also scans W - 2 wobble, W and W + 2 wobble (frames each) and the servo's precise depth
  // estimate then uses the measured response d(G+ - G-)/dW instead of the model's slope where it is
  // measured well (DesiredView::LevelSharpness).
  bool measure_depth_response = true;
  // At most this many frames at each of W + j wobble, j = -2 .. 2, for the response and f^*. They are
  // scanned in rounds of one frame per working distance, and (adaptive_response_frames) only while the
  // level setDesired would pick still needs them: its response below response_stop_snr times its own std,
  // its goal f^* predicted noisier than response_stop_goal_std, or its pair noise possibly large enough to
  // widen the depth band (k std above converge_depth, from the std's own uncertainty). A well-textured
  // sample (gold) stops after a round or two; a faint one scans them all (docs/servo.md).
  int depth_response_frames = 24;
  bool adaptive_response_frames = true;
  double response_stop_snr = 20;
  double response_stop_goal_std = 0.15e-6;  // metres
  // A level whose goal f^* (from the desired frames' G means) is predicted noisier than this does not
  // converge in depth: the loop cannot average that bias away (docs/servo.md). Before, its band stayed
  // converge_depth, and on the sparse texture (f^* std 0.8 .. 1.2 um from 31 frames a side) runs stopped on a
  // mean within 0.3 um of a goal that was itself 1 .. 2 um off. To reach it, acquireDesired scans more
  // frames at W +- wobble alone after the depth_response_frames rounds, while its std is above
  // extra_goal_depth_std, up to max_goal_frames a side.
  double max_goal_depth_std = 0.6e-6;
  double extra_goal_depth_std = 0.3e-6;
  int max_goal_frames = 256;
  // Scan speed from the sample (docs/servo.md, "A faint sample: a slower scan"). Where the least noisy
  // level's predicted pair std of f^ at the microscope's scan speed exceeds target_depth_pair_std,
  // acquireDesired scans the desired view again at a slower speed: on a faint texture the frame noise
  // dominates G, whose pair std then falls about as the noise variance, and a frame of k times the dwell
  // gives what k^2 frames would. The speed is the fastest whose measured frame noise (two frames each, probed
  // in turn) promises the target, at most slowest_scan_speed (and the microscope's limit); the servo then
  // scans at it (DesiredView::scan_speed). Off: the microscope's speed, whatever the sample. The target:
  // the goal f^* from the references and the response rounds alone (about 32 frames a side, std pair std /
  // sqrt(32)) within extra_goal_depth_std (0.3 um) needs a pair std of 1.7 um; 1.5 leaves a margin.
  bool adapt_scan_speed = true;
  double target_depth_pair_std = 1.5e-6;  // metres
  int slowest_scan_speed = 8;

  // The SEM's slow image drift (0.1 .. 1 nm/s) is a ramp the proportional law lags by drift x T / gain: on
  // a slow scan (7.5 s frames) about 3 nm, most of converge_translation. On the finest rung the loop
  // integrates the x, y steps into a feed-forward velocity of the view (drift_gain: the integral's share of
  // the proportional gain per frame; 0: off), at most max_drift_speed (docs/servo.md, "Image drift").
  double drift_gain = 0.1;
  double max_drift_speed = 5e-9;  // m/s

  double max_linear_speed = 100e-6;  // m/s, besides the stage's own limits
  double max_angular_speed = 0.05;   // rad/s

  // Convergence: the remaining displacement estimated by the full-size Gauss-Newton step, held for
  // `converge_consecutive` iterations (n) on the finest rung, each DoF within max(its tolerance below,
  // converge_k times its predicted std): the photometric step's from the residual noise and J^T J, the
  // depth's from the measured noise of f^ (docs/servo.md, "Stop rules from the measured uncertainty"). The
  // tolerances are the floor: a sample whose estimate is noisier converges on a wider band, over the same n
  // frames. converge_k = 0: the tolerances alone (the rule before).
  double converge_k = 2.0;
  double converge_translation = 4e-9;  // m (x, y in the SEM frame)
  double converge_rotation_z = 2e-5;   // rad (about the beam)
  double converge_rotation_xy = 5e-4;  // rad
  double converge_depth = 0.3e-6;      // m, |f^ - f^*| (running mean)
  int converge_consecutive = 6;
  // ... and only while the finest rung's photometric residual is within this many times the one the noise
  // alone leaves: the desired view's frame noise times sqrt(1 + 1 / reference frames) (where the finest rung
  // is level 0 unsmoothed and the view measured its noise; 0: off). Measured at convergence on every bank
  // texture at 1000x and on gold at 5000x: 1.000 +- 0.003 of it. A view lost to a fast image drift (1e-7
  // m/s) was declared converged 2.8 um off with the residual at 1.9 of it.
  double max_residual_ratio = 1.2;
  double stall_speed = 0;  // stop (not converged) when |command| stays below this ... (0: off)

  // Safety.
  double divergence_ratio = 3.0;      // photometric RMS above this times the rung's best: diverged
  int divergence_patience = 3;        // ... for this many consecutive iterations
  double lost_texture_min_std = 2.0;  // grey levels: a flatter frame is blank
  double saturated_fraction = 0.5;    // fraction of pixels at 0 or 255 that makes a frame lost

  void validate() const;                     // throws semvs::Error naming the bad field
  DepthFeatureOptions depthFeature() const;  // the depth feature's share of these options
};

// What the servo knows about the goal. A lab acquires these at the desired pose (acquireDesired).
struct DesiredView {
  cv::Mat image_plus;           // CV_32F, at working distance W + wobble
  cv::Mat image_minus;          // CV_32F, at W - wobble
  double working_distance = 0;  // W, metres
  double wobble = 0;
  vpHomogeneousMatrix cMs;  // the desired sample pose in the SEM frame (its plane gives Z per pixel)
  // Means over the single frames of each side of the WobbleSample measures (the loop compares single
  // frames with them: the noise's share of G, which depends on the blur through clipping, is then the
  // same). Required by setDesired().
  WobbleSample plus, minus;
  // Frame-to-frame std of G_far over those single frames (pooled over the two sides; 0: not measured): the
  // noise of the far estimate at the goal, which sets where it may take over (DepthFeature::farSwitch).
  double G_far_std = 0;
  // Per depth level (index = level, 0 .. 2): the mean and the std over the single frames of G at each side
  // (acquireDesired measures them; empty: the servo uses depth_level and plus / minus, and learns the
  // noise of f^ in the loop).
  // response: d(G+ - G-)/dW measured by scanning the desired pose at W - 2 wobble, W and W + 2 wobble as well
  // (per metre; the model's slope, dG/dvar of the averaged frames, is inflated by their noise where the
  // texture is faint, so the loop measures it).
  struct LevelSharpness {
    double G_plus = 0, G_minus = 0;          // means (the references' frames and the response's at +- wobble)
    double G_plus_std = 0, G_minus_std = 0;  // frame-to-frame std (pooled over the working distances)
    int frames_plus = 0, frames_minus = 0;   // frames in G_plus, G_minus
    double response = 0, response_std = 0;
    int noise_dof = 0;  // degrees of freedom of the std: frames minus working distances
  };
  std::vector<LevelSharpness> levels;
  int response_frames = 0;  // frames acquireDesired scanned for the response, besides the references
  // The microscope's scan speed the frames were taken at (0: not recorded); HybridServo::run() scans at it,
  // since f^* and the noise figures above hold at that speed only.
  int scan_speed = 0;
  int reference_frames = 0;  // frames averaged into each reference (0: not recorded)
  // The mean end-of-scan time of the references' frames (the microscope's clock): when the goal was seen.
  // The SEM's slow image drift moves the view after it, and the servo follows the view.
  double reference_time = 0;
  // Seconds of the microscope's clock the view took, from the first frame's scan to the last's end (every
  // scan speed tried and its probes included).
  double acquisition_time = 0;
  // adapt_scan_speed: each scan speed acquireDesired took the view at, in order, with the frame noise it
  // measured there (std of two frames' difference / sqrt 2, grey levels) and the least predicted pair std of
  // f^ (metres; infinity: no level's response had the right sign). The last entry is the view's.
  struct ScanSpeedTrial {
    int scan_speed = 0;
    double frame_noise_std = 0;
    double pair_depth_std = 0;
    bool response_measured = false;  // the pair std is from a measured response (else a rough figure)
  };
  std::vector<ScanSpeedTrial> scan_speed_trials;
};

// The predicted std of a remaining-displacement estimate, per DoF of the sample in the SEM frame.
struct PoseStd {
  double x_m = 0, y_m = 0, z_m = 0;
  double rx_deg = 0, ry_deg = 0, rz_deg = 0;
};

// Acquires `frames` frames at W + wobble and at W - wobble (options.wobble) at the microscope's current
// scan speed (the one the loop will run at), averages them into the references, records the per-frame
// sharpness measures with the options' depth levels, and restores W. With frames > 1 it also records the
// frame-to-frame scatter of G on levels 0 .. 2 and (measure_depth_response) scans up to
// depth_response_frames more frames at each of W + j wobble, j = 2 .. -2, for the response and f^*
// (DesiredView::levels; adaptive_response_frames: only as many as the chosen level needs). With
// adapt_scan_speed, a view too faint for the depth at the current scan speed is taken again at a slower one,
// and the microscope is left at the speed of the view returned (DesiredView::scan_speed_trials).
Status acquireDesired(Microscope& sem, const HybridServoOptions& options, int frames,
                      const vpHomogeneousMatrix& cMs, DesiredView* out);

struct ServoIteration {
  int iteration = 0;
  double time = 0;             // clock time at the end of the frame
  std::string phase;           // "register", "level2", "level1", "level0"
  int parity = 0;              // +1: frame at W + wobble, -1: at W - wobble
  double photometric_rms = 0;  // grey levels, on the rung's image
  double focus_error = 0;      // f^ (NaN until the first wobble pair)
  double desired_focus_error = 0;
  Vector6d step = Vector6d::Zero();  // estimated remaining sample displacement in c (LM step; vz: depth)
  // Predicted std of step (photometric DoFs: sigma^2 of the residual through the LM step's (J^T J, mu);
  // vz: the running mean of the depth error's, from the measured noise of f^). 0 where not driven.
  Vector6d step_std = Vector6d::Zero();
  double filtered_depth_error = 0;      // the running mean of f^ - f^* the convergence test uses
  Vector6d command = Vector6d::Zero();  // stage twist sent (pivot, F)
  double mu = 0;
  StagePose pose;  // the stage's reported pose at the frame
  // Registration phase only: the match's peak and confidence (CoarseRegistration::response,
  // peak_to_sidelobe, second_peak_ratio).
  double registration_response = 0, registration_psr = 0, registration_second_peak = 0;
};

struct ServoSummary {
  bool converged = false;
  StopReason stop_reason = StopReason::kIterationBudget;
  std::string message;
  int iterations = 0;
  int registration_moves = 0;
  double start_time = 0, end_time = 0;  // clock times
  // Singular values of the Jacobian actually used on the finest rung (J = -L cV_F FJ with the depth row),
  // columns scaled to um and mrad and the photometric rows by 1/sqrt(N): grey levels (RMS) per um / mrad,
  // the depth row in um of focus error per um.
  std::vector<double> jacobian_singular_values;
  std::vector<double> photometric_singular_values;  // the photometric block alone (one ~0: vz unseen)
  int stage_limit_violations = 0;  // commands the stage had to saturate or refused for its limits
  int limit_interventions = 0;     // commands this loop scaled down to stay inside the limits
  // The predicted std of the last finest-rung iteration's remaining-displacement estimate (ServoIteration::
  // step_std; z: of the depth error's running mean and of the goal f^* together). All 0 if the loop never
  // reached the finest rung.
  PoseStd final_pose_std;
  int depth_level = 0;  // the level the depth feature measured sharpness on (adapt_depth_level)
  // The SEM was set back to the desired working distance W at the end (retried once). false: it may be left
  // at W +- wobble; the message gives the microscope's answer.
  bool working_distance_restored = true;
  std::vector<ServoIteration> history;
  // Converged, and the SEM left at W: what a caller that needs the goal reached tests.
  bool ok() const { return converged && working_distance_restored; }
  // The one-line report, as AutofocusResult::summary() is the autofocus one: "converged after 57
  // iterations (converged: ...)".
  std::string brief() const;
  std::string toString() const;  // the same as brief()
};

class HybridServo {
 public:
  // cMf: the stage base in the SEM frame; camera: the SEM's camera model, parallel, of the frames' size (a
  // calib.yaml through loadCameraModel, or the simulator's); beam: the SEM's defocus model at its settings.
  // Throws semvs::Error for a perspective or invalid camera.
  HybridServo(Microscope& sem, Stage& stage, const vpHomogeneousMatrix& cMf, const CameraModel& camera,
              const BeamModel& beam, const HybridServoOptions& options = {});

  // Prepares the references of every rung (allocates; done once).
  void setDesired(const DesiredView& desired);

  // Runs the loop until a stop criterion; the stage is stopped on return, whatever the reason.
  ServoSummary run(const std::function<void(const ServoIteration&)>& on_iteration = {});

  // One fine iteration's features and law without device I/O: the frame (CV_8U, level 0) taken at parity
  // (+1/-1), the stage pose and pivot; fills the sample-frame step and the stage command. Used by run() and
  // by the benchmark; does not allocate after the first call.
  void fineStep(const cv::Mat& frame, int parity, int rung, const StagePose& pose, ServoIteration* out);

  const HybridServoOptions& options() const { return options_; }
  // The depth feature's level (adapt_depth_level) and its std of one pair's error (metres).
  int depthLevel() const { return depth_level_; }
  double depthErrorStd() const { return depth_.errorStd(); }

 private:
  bool frameLost(const cv::Mat& image, std::string* why) const;
  Status applyCommand(const Vector6d& u, const StagePose& pose, ServoIteration* it, ServoSummary* summary);
  // A stage without velocity control (Stage::supportsVelocity): the command as a pose target.
  Status streamTarget(const Vector6d& xi, const StagePose& pose);
  // The predicted std of the photometric step of the rung's DoFs (the rest 0).
  Vector6d photometricStepStd(int rung, double axis_depth) const;
  // The depth feature on the least noisy level of the desired view's (adapt_depth_level), its noise prior
  // set.
  DepthFeature makeDepthFeature(const DesiredView& d);

  Microscope& sem_;
  Stage& stage_;
  vpHomogeneousMatrix cMf_;
  // The depth along the beam of the desired sample plane where the optical axis meets it, its normal, and
  // cMf as Eigen (fineStep carries the depth's running mean with the stage's motion, allocation-free).
  Eigen::Matrix4d cMf_e_ = Eigen::Matrix4d::Identity();
  Eigen::Vector3d plane_normal_ = Eigen::Vector3d::UnitZ();
  double axis_depth_ = 0;
  StagePose depth_pose_;  // the stage pose of the last fineStep (have_depth_pose_)
  bool have_depth_pose_ = false;
  double axisDepthChange(const StagePose& from, const StagePose& to) const;
  CameraModel camera_;
  BeamModel beam_;
  HybridServoOptions options_;
  DesiredView desired_;
  // The three parts: the features, the law (the loop is run()).
  PhotometricPyramidFeature photometric_;
  DepthFeature depth_;
  HybridLaw law_;
  // Buffers kept between iterations (no allocation in the loop).
  FeatureEquations photometric_eq_, depth_eq_;
  HybridLawOutput law_out_;
  Eigen::Vector2d drift_velocity_ = Eigen::Vector2d::Zero();  // the view's x, y velocity at p, in c (m/s)
  vpColVector command_, applied_;
  double frame_time_ = 0.2;
  int depth_level_ = 1;
  // false: no level's depth response was measured, and the noise of f^ is not known on its true scale.
  bool depth_std_known_ = true;
  // true: the desired view was measured and no level's response stood out of its noise: the depth
  // estimate's scale is unknown, and the loop does not declare convergence.
  bool depth_unmeasured_ = false;
  double goal_depth_std_ = 0;  // metres: the predicted std of f^* (a bias of the whole run)
  // true: the depth level was chosen on the desired view's measured noise (its goal f^* std and pair std
  // known): the depth converges only where both allow it (max_goal_depth_std, max_depth_mean_std).
  bool depth_noise_measured_ = false;
};

}  // namespace semvs
