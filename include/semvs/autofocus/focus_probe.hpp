#pragma once
// The one primitive every static autofocus method is built on: "set this working distance, scan a frame,
// measure its sharpness". It keeps the settings inside the microscope's limits, counts frames against a
// budget, records the trace, remembers the last working distance at which a good frame was scanned, and on
// a fault ends the run cleanly (that working distance set back, the result filled in).

#include "semvs/autofocus/autofocus_result.hpp"
#include "semvs/devices/frame.hpp"
#include "semvs/devices/microscope.hpp"
#include "semvs/features/frame_check.hpp"
#include "semvs/features/sharpness.hpp"

#include <opencv2/core/types.hpp>

namespace semvs {

struct FocusProbeOptions {
  SharpnessMeasure measure = SharpnessMeasure::kNormalizedVariance;  // Kudryavtsev et al.'s, for SEM noise
  cv::Rect roi;         // region measured; empty: the whole frame
  int max_frames = 40;  // frame budget of one run (a run that needs more stops with kFrameBudget)
  // A blank or saturated frame is no measurement: it is scanned again, at most this many times in a row,
  // then the run stops with kLostTexture. Discarded frames do not count against max_frames.
  FrameCheckOptions frame_check = focusSearchFrameCheck();
  int max_reacquisitions = 2;
  // The scan speed from the sample. Where the noise of the first frame (estimated from the frame itself,
  // features/noise_estimate.hpp) makes up more than `max_noise_share` of its grey-level variance, the texture
  // barely moves the sharpness above the noise and the search scans slower: at the fastest speed whose noise,
  // predicted from the first frame's as variance x frame time / the slower frame time (shot noise: variance
  // ~ 1 / dwell), brings that share to `target_noise_share`, at most `slowest_scan_speed` (Zeiss numbering:
  // higher is slower). That first frame then counts against the budget but is no measurement; the
  // microscope's speed is set back at the end of the run. A device that cannot change its speed
  // (kNotSupported) keeps its own.
  bool adapt_scan_speed = true;
  double max_noise_share = 0.9;
  double target_noise_share = 0.3;
  int slowest_scan_speed = 8;
  // A search's convergence stands only where the log-sharpness over its frames spans at least this many
  // times its per-frame noise, predicted from each frame's pixel noise and variance (normalized variance:
  // sd(ln S) = sqrt(2 n^4 + 4 n^2 s^2) / (sqrt(N) (s^2 + n^2)), n the noise, s^2 the texture's variance, N
  // the pixels). Below it the run ends `no focus signal` with the starting working distance set back: on a
  // uniform or featureless field the searches had claimed convergence 1 to 12 DOF away. 0: not checked.
  double min_signal_sigmas = 6;
  void validate() const;
};

// Scans one frame that holds texture: a blank or saturated frame (frameLost) is scanned again, at most
// `max_reacquisitions` times, each counted in *lost_frames. Returns the acquire() failure; or
// kNumericalFailure naming the last lost frame, with *lost_texture set; or kOk with a textured frame.
Status acquireTextured(Microscope& microscope, const FrameCheckOptions& check, int max_reacquisitions,
                       Frame* frame, int* lost_frames, bool* lost_texture);
// The stop reason for a failed acquire(): kStopped when it (or the stage command of a moving sample) was
// stopped on request, kStageFault when the microscope moves the sample and its stage command failed
// (MovingSampleMicroscope), kFrameTimeout on kTimeout, else kAcquireFailed.
AutofocusStop acquireFailureStop(const Microscope& microscope, const Status& status);

class FocusProbe {
 public:
  FocusProbe(Microscope& microscope, const FocusProbeOptions& options);

  // Clamps wd into the microscope's working-distance limits.
  double clamp(double wd) const;
  // Sets the (clamped) working distance, scans one frame and measures it. On failure returns the status
  // and records which kind of fault it was (see fault()); nothing else changes.
  Status measureAt(double wd, double* sharpness);

  int frames() const { return frames_; }
  bool budgetLeft() const { return frames_ < options_.max_frames; }
  // Best sample so far (the first one if all are equal); undefined before the first frame.
  const FocusSample& best() const { return trace_[best_]; }
  const std::vector<FocusSample>& trace() const { return trace_; }
  // Marks the latest sample's estimate (for the trace).
  void setEstimate(double estimate);
  double lastGoodWorkingDistance() const { return last_good_wd_; }
  Microscope& microscope() { return microscope_; }

  // Ends a run normally: sets `estimate` (clamped) and fills the result. If that last set fails the result
  // says so (kSetFailed, last good working distance restored).
  AutofocusResult finish(double estimate, AutofocusStop stop, bool converged);
  // Ends a run after the failed measureAt() whose status is `status`: sets the last good working distance
  // back and fills the result with the fault.
  AutofocusResult fail(const Status& status);

 private:
  AutofocusResult baseResult() const;

  // On the first frame: the noise share, and a slower speed if the sample needs it. *rescan: the frame was
  // scanned at another speed than the search's and must be scanned again.
  Status chooseScanSpeed(bool* rescan);
  // The microscope's speed before the run, set back (once) at its end.
  void restoreScanSpeed(AutofocusResult* r);

  Microscope& microscope_;
  FocusProbeOptions options_;
  int initial_speed_ = 0;
  bool speed_chosen_ = false;
  double noise_share_ = 0;
  double initial_wd_ = 0;
  double log_noise_sum_ = 0;  // the predicted per-frame sd of ln S, summed over the measured frames
  int log_noise_count_ = 0;
  // The normalized variance's predicted per-frame sd of ln S on the frame just scanned.
  double predictedLogNoise(const cv::Mat& image) const;
  // converged runs on a flat log-sharpness: not converged, kNoFocusSignal, the start set back.
  bool noFocusSignal() const;
  Frame frame_;
  std::vector<FocusSample> trace_;
  size_t best_ = 0;
  int frames_ = 0;
  int lost_frames_ = 0;
  double last_good_wd_;
  AutofocusStop fault_ = AutofocusStop::kAcquireFailed;
};

}  // namespace semvs
