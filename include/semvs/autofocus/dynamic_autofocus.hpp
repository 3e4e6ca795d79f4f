#pragma once
// Dynamic autofocus on a moving sample: Algorithm 1 of Kudryavtsev, Dembele, Piat, "Autofocus on moving
// object in scanning electron microscope" (docs/references.md). The focus
// estimate theta is updated every two frames by Adam on a centred difference of the normalized variance,
// the two frames scanned at theta + d dtheta then theta - d dtheta with d = +-1 drawn at random for each
// pair (so that the sample's motion between the two frames does not bias the sign of the derivative). The
// microscope never sits at theta: the working distance dithers around it by dtheta.
//
// Units. Adam's step is about alpha per update whatever the sharpness scale (m / sqrt(v) is about 1 for a
// steady gradient), so alpha carries the unit of theta. The paper's alpha = 0.004 with dtheta = 1e-6 m only
// makes sense with theta in millimetres for the update: 4 um per update, i.e. "after two iterations the
// object stays within +-alpha" at 10 um/s and 4.5 Hz (4.4 um per pair); read in metres it would be 4 mm.
// So theta_unit = 1e-3 m and the derivative is taken per millimetre; dtheta stays in metres.
//
// Improvements over the paper (off in paperOptions(), on in improvedOptions()):
//  - velocity prediction: each frame is scanned at the focus predicted for its mid-scan time from an
//    estimated focus velocity, so that the two frames of a pair see the sample at the same defocus (the
//    motion term that the random d only averages out is removed) and the estimate does not lag at speed;
//  - adaptive gain (update = kModel): instead of Adam's normalised step of about alpha, whose fixed size caps
//    the speed it can follow (alpha per pair: 9 um/s at 4.5 Hz), the pair's log-sharpness slope is turned
//    into a focus offset with the local curvature of the log-sharpness curve, measured by a three-frame
//    log-quadratic fit at start (Rudnaya's model, fit_autofocus.hpp). The step is then proportional to the
//    offset (Newton's step), and an alpha-beta filter on (focus, velocity) takes it with gains
//    position_gain, velocity_gain. The curvature is in log-sharpness, so a change of the maximum sharpness
//    (a rotating sample) does not change the gain;
//  - Kalman filter and adaptive dither (filter = kKalman, dither_gain > 0; improvedOptions()): the offset
//    goes into a (focus, velocity) Kalman filter whose measurement noise follows the dither and whose
//    process noise adapts to the innovations, and the dither follows the filter's predicted std: every
//    scanned frame is off focus by the dither plus the estimate's error, so the dither is kept as small as
//    the measurement the filter needs allows (docs/autofocus.md);
//  - Tenengrad (measure = kTenengrad): ln of the mean-normalised Tenengrad responds to defocus 1.6x as much
//    per unit of its frame-to-frame noise as ln of the normalized variance on the simulated SEM, so that each
//    pair measures the offset more precisely at the same dither.
// The per-frame work (one pass of integer sums over the frame and a few scalars) allocates nothing.

#include "semvs/autofocus/autofocus_result.hpp"
#include "semvs/autofocus/focus_scale.hpp"
#include "semvs/devices/frame.hpp"
#include "semvs/devices/microscope.hpp"
#include "semvs/features/frame_check.hpp"
#include "semvs/features/sharpness.hpp"

#include <opencv2/core/types.hpp>

#include <cmath>
#include <cstdint>
#include <functional>
#include <random>
#include <vector>

namespace semvs {

struct DynamicAutofocusOptions {
  // Algorithm 1 of Kudryavtsev et al.
  double alpha = 0.004;  // Adam step in theta units per update
  double beta1 = 0.6;
  double beta2 = 0.6;
  double epsilon = 1e-8;         // under the square root, as in Eq. 12
  double theta_unit = 1e-3;      // metres per theta unit in the update (the paper's mm; see above)
  double dtheta = 1e-6;          // metres; 0: dtheta_dof * DOF
  double dtheta_dof = 1.0 / 32;  // used when dtheta = 0; at most 1/4 (the paper: at least 4x below the DOF)
  FocusScale scale;              // the DOF (for dtheta_dof and the kModel calibration and limits)
  cv::Rect roi;                  // region measured; empty: the whole frame
  uint64_t seed = 1;             // of the random evaluation direction d

  // Improvements (see above).
  enum class Update { kAdam, kModel } update = Update::kAdam;
  bool predict_velocity = false;
  double velocity_gain = 0.4;  // kModel: alpha-beta filter's beta (velocity += gain * innovation / pair
                               // time); kAdam: velocity += gain * step / pair time
  double position_gain = 0.7;  // kModel: alpha-beta filter's alpha
  double calibration_step_dof = 0.4;  // kModel: the start's three frames at theta0 and theta0 -+ this * DOF
                                      // (inside the DOF, so that even these frames are sharp)
  // kModel: where the start's curvature is not above the noise (c > -curvature_sigmas x its std, from
  // log_sharpness_noise), the start frames are taken again further out, at theta0 -+ each of these steps in
  // turn (DOF), two frames each: a photograph at 1000x shows its curvature at 1 DOF, sparse particles at 3,
  // while a step of 0.25 DOF only resolves gold's. Where none shows one, the sample does not tell the focus
  // at this scan speed and the run stops (kNoFocusSignal) with the working distance set back to theta0:
  // tracking on a curvature of noise walked faint samples 1.4 mm away. Empty: no widening (a flat start
  // uses the prior width).
  std::vector<double> calibration_widen_dof = {1.0, 3.0};
  double curvature_sigmas = 3.0;
  double max_width_dof = 30;  // kModel: the measured width's bound (a faint sample's curve is wide)
  // kModel + kKalman: the lock test. A pair whose mean log-sharpness (dither-corrected) lies below the best
  // of the last `lock_window` pairs by more than the drop the curve has at `lock_drop_dof` DOF from its peak
  // ((lock_drop_dof DOF)^2 / (2 w^2); tested only where that is at least 5 x log_sharpness_noise),
  // `lock_pairs` times in a row, means the estimate has left the peak
  // (from a start 2 or 3 DOF out, the approach read as a 30 um/s motion carried it through the focus and on
  // along the flat far flank, 2.6 mm): the velocity is reset and the start measured again at the best pair's
  // focus estimate. lock_window 0: no lock test.
  int lock_window = 20;
  double lock_drop_dof = 1.5;
  int lock_pairs = 3;
  double max_offset_dof = 0.5;  // kModel: largest offset one pair may report (the model holds near the peak)
  double max_speed = 200e-6;    // m/s, bound on the predicted focus velocity

  // kModel: the filter that takes the pairs' offsets. kAlphaBeta: fixed gains position_gain,
  // velocity_gain. kKalman: a (focus, velocity) Kalman filter whose measurement noise follows the dither
  // (R = w^4 sigma^2 / (2 dtheta^2), sigma the per-frame noise of ln S, estimated online from the pairs'
  // sums) and whose process noise adapts to the innovations, so that it is narrow on a slow sample and wide
  // on a fast one; with dither_gain > 0 the dither follows the filter's uncertainty.
  enum class Filter { kAlphaBeta, kKalman } filter = Filter::kAlphaBeta;
  // kKalman: the dither is dither_gain * the predicted focus std, within [dtheta_min_dof, dtheta_dof] * DOF
  // (dtheta = 0) or [dtheta_min_dof * DOF, dtheta]. 0: a fixed dither. The scanned error's mean square is
  // dither^2 + P; with P ~ R^(3/4) ~ dither^(-3/2) (a second-order filter) its minimum is at dither =
  // sqrt(3/4 P), about 0.87 (improved: 1.0, see improvedOptions()).
  double dither_gain = 0;
  double dtheta_min_dof = 1.0 / 32;
  double process_noise = 1e-10;      // kKalman: initial white-acceleration density, m^2/s^3
  double process_noise_min = 1e-13;  // its adaptation's bounds, m^2/s^3
  double process_noise_max = 1e-7;
  double process_noise_rate = 0.15;  // per pair (improved: 0.03): q *= exp(rate * (NIS - 1)), NIS capped at 9
  double log_sharpness_noise = 0.003;  // kKalman: per-frame std of ln S for the first pair (then estimated)
  double noise_rate = 0.1;             // per pair, its exponential averaging weight
  // The per-frame sharpness runDynamicAutofocus measures (update() takes it from the caller). The paper's
  // normalized variance, or the mean-normalised Tenengrad (features/sharpness.hpp): on the simulated
  // SEM (1000x, scan speed 2) the noise of ln S is dominated by the signal x noise cross term, which no
  // low-pass (binning) reduces, and a gradient measure has 1.5x the defocus response per unit of that noise
  // (docs/autofocus.md; improved: kNormalizedTenengrad).
  SharpnessMeasure measure = SharpnessMeasure::kNormalizedVariance;
  // runDynamicAutofocus: a blank or saturated frame is no measurement; it is scanned again at the same
  // setting, at most this many times in a row, then the run stops with kLostTexture (focus_probe.hpp).
  FrameCheckOptions frame_check = focusSearchFrameCheck();
  int max_reacquisitions = 2;

  void validate() const;  // throws semvs::Error naming the bad field
};
DynamicAutofocusOptions paperOptions();  // Algorithm 1 exactly
// kModel, velocity prediction, Kalman filter, dither 1.0 x the focus std within [DOF / 32, DOF / 8],
// Tenengrad.
DynamicAutofocusOptions improvedOptions();
// The previous improved variant, for comparison: alpha-beta filter, fixed dither DOF / 8.
DynamicAutofocusOptions alphaBetaOptions();

// The sharpness options.measure asks for, on an 8-bit frame (over options.roi): no allocation.
double dynamicSharpness(const DynamicAutofocusOptions& options, const cv::Mat& image);

// The algorithm as a state machine, for loops that own the microscope: start() gives the first working
// distance to set, then each update() takes the frame scanned at the last setting and returns the next.
class DynamicAutofocus {
 public:
  explicit DynamicAutofocus(const DynamicAutofocusOptions& options = {});

  // theta0: the initial focus estimate (the paper: a sample in soft focus); dof: the depth of field in
  // metres; wd_min/max: the microscope's limits. Returns the first working distance to set.
  double start(double theta0, double dof, double wd_min, double wd_max, double t0);
  // `sharpness` of the frame scanned at the last returned setting, between scan_start and timestamp; `next_
  // scan_mid` is when the next frame will be half scanned. Returns the next working distance to set.
  double update(double sharpness, double timestamp, double next_scan_mid);

  double theta() const { return theta_; }        // metres, the focus estimate
  double velocity() const { return velocity_; }  // m/s, the predicted focus velocity (0 if not predicting)
  double dtheta() const { return dtheta_; }      // metres, the dither of the pair being scanned
  // kKalman: the focus estimate's std (metres), the process noise (m^2/s^3), the ln S noise std.
  double focusStd() const { return std::sqrt(p_zz_); }
  double processNoise() const { return q_; }
  double logSharpnessNoise() const { return std::sqrt(noise_var_); }
  // kModel: the log-sharpness curve's width w (ln S = c - (W - W*)^2 / (2 w^2)), metres; 0 before
  // calibration.
  double curveWidth() const { return width_; }
  int updates() const { return updates_; }
  // kModel: the start found no curvature above the noise at any step: theta() is theta0 again, and the
  // caller should stop (runDynamicAutofocus: kNoFocusSignal).
  bool refused() const { return refused_; }
  // kModel + kKalman: how many times the lock test sent the run back to its start measurement.
  int reacquisitions() const { return reacquisitions_; }

 private:
  double clampWd(double wd) const;
  double predictedTheta(double t) const;
  double calibrate(double sharpness, double timestamp, double next_scan_mid);
  // kModel: the level's curvature, if above the noise: the width and the vertex from it.
  bool levelCurvature(int level, double sigmas, double* width, double* vertex) const;
  double calibrationStep(int level) const;
  // The prior of (focus, velocity) before the first pairs: the start places the focus within a fraction of
  // the DOF, the velocity is unknown (a quarter of a DOF per second).
  void resetTrackCovariance();
  // The start's frames around theta0 (start(), and again after a lost lock).
  double beginCalibration(double theta0);
  // The lock test on the pair just taken (mean log-sharpness l); true if the start is to be measured again.
  bool lostLock(double l);
  double startPair(double next_scan_mid);
  void kalmanUpdate(double offset, double log_sum, double pair_time);
  void predictCovariance(double dt, double* pzz, double* pzv, double* pvv) const;

  DynamicAutofocusOptions o_;
  std::mt19937_64 rng_;
  double theta_ = 0, theta_time_ = 0, velocity_ = 0;
  double m_ = 0, v_ = 0;
  double dtheta_ = 0, dof_ = 0, wd_min_ = 0, wd_max_ = 0, width_ = 0;
  double f_first_ = 0, wd_set_ = 0;
  // The start frames: theta0, then theta0 -+ each calibration step (0.25 DOF, then the widening ones).
  static constexpr int kMaxCalibration = 9;
  double calib_wd_[kMaxCalibration] = {}, calib_s_[kMaxCalibration] = {};
  int calib_level_ = 0, calib_index_ = 0;
  double theta0_ = 0;
  bool refused_ = false;
  // The lock test: the last pairs' mean log-sharpness and focus estimates (a ring), the count of pairs in a
  // row below the drop, the re-acquisitions so far.
  static constexpr int kMaxLockWindow = 64;
  double lock_l_[kMaxLockWindow] = {}, lock_theta_[kMaxLockWindow] = {};
  int lock_n_ = 0, lock_head_ = 0, lock_low_ = 0, reacquisitions_ = 0;
  // kKalman: covariance of (focus, velocity), process noise, ln S noise variance, the last two pairs'
  // dither-corrected log-sharpness sums (their changes measure the noise) and how many pairs were summed.
  double p_zz_ = 0, p_zv_ = 0, p_vv_ = 0, q_ = 0, noise_var_ = 0, last_sum_[2] = {0, 0};
  double last_pair_time_ = 0;
  int noise_samples_ = 0, sums_ = 0;
  int calib_ = 0;  // kModel: calibration frames still to scan at this level
  int d_ = 1, phase_ = 1, updates_ = 0;
};

struct DynamicRunOptions {
  int frames = 200;          // frames to run for
  double initial_theta = 0;  // metres; 0: the microscope's current working distance
};

// Optional per-frame hook (after the frame, before the next setting): e.g. to move the sample or log.
using DynamicFrameHook = std::function<void(const Frame& frame, const FocusSample& sample)>;

struct DynamicResult {
  AutofocusResult summary;       // frames_used, final estimate (theta), stop reason, trace
  std::vector<double> theta;     // per frame: the estimate after the frame (metres)
  std::vector<double> velocity;  // per frame: the predicted focus velocity (m/s)
  int reacquisitions = 0;        // times the lock test sent the run back to its start measurement
};

// Runs the loop on the microscope for options.frames frames (or until a fault: on a frame timeout, a refused
// setting, a stage fault or lost texture it stops, sets the last good working distance back and says why).
DynamicResult runDynamicAutofocus(Microscope& microscope, const DynamicAutofocusOptions& options,
                                  const DynamicRunOptions& run, const DynamicFrameHook& hook = nullptr);

}  // namespace semvs
