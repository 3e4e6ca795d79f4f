#pragma once
// Dynamic autofocus on a moving sample: seed 002's Algorithm 1 (Kudryavtsev, Dembele, Piat). The focus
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
//    (a rotating sample) does not change the gain.
// The per-frame work (one pass of integer sums over the frame and a few scalars) allocates nothing.

#include "semvs/autofocus/autofocus_result.hpp"
#include "semvs/autofocus/focus_scale.hpp"
#include "semvs/devices/frame.hpp"
#include "semvs/devices/microscope.hpp"

#include <opencv2/core/types.hpp>

#include <cstdint>
#include <functional>
#include <random>

namespace semvs {

struct DynamicAutofocusOptions {
  // Algorithm 1 (seed 002).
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
  double max_offset_dof = 0.5;  // kModel: largest offset one pair may report (the model holds near the peak)
  double max_speed = 200e-6;    // m/s, bound on the predicted focus velocity

  void validate() const;  // throws semvs::Error naming the bad field
};
DynamicAutofocusOptions paperOptions();     // Algorithm 1 exactly
DynamicAutofocusOptions improvedOptions();  // kModel, velocity prediction, dtheta = DOF / 8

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
  double dtheta() const { return dtheta_; }      // metres, the dither in use
  // kModel: the log-sharpness curve's width w (ln S = c - (W - W*)^2 / (2 w^2)), metres; 0 before
  // calibration.
  double curveWidth() const { return width_; }
  int updates() const { return updates_; }

 private:
  double clampWd(double wd) const;
  double predictedTheta(double t) const;
  double calibrate(double sharpness, double timestamp, double next_scan_mid);
  double startPair(double next_scan_mid);

  DynamicAutofocusOptions o_;
  std::mt19937_64 rng_;
  double theta_ = 0, theta_time_ = 0, velocity_ = 0;
  double m_ = 0, v_ = 0;
  double dtheta_ = 0, dof_ = 0, wd_min_ = 0, wd_max_ = 0, width_ = 0;
  double f_first_ = 0, wd_set_ = 0;
  double calib_wd_[3] = {0, 0, 0}, calib_s_[3] = {0, 0, 0};
  int calib_ = 0;  // kModel: calibration frames still to scan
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
};

// Runs the loop on the microscope for options.frames frames (or until a fault: on a frame timeout or a
// refused setting it stops, sets the last good working distance back and says why).
DynamicResult runDynamicAutofocus(Microscope& microscope, const DynamicAutofocusOptions& options,
                                  const DynamicRunOptions& run, const DynamicFrameHook& hook = nullptr);

}  // namespace semvs
