#include "semvs/autofocus/focus_probe.hpp"

#include "semvs/devices/sample_motion.hpp"
#include "semvs/features/noise_estimate.hpp"
#include "semvs/features/sharpness.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <string>

namespace semvs {

void FocusProbeOptions::validate() const {
  if (max_frames < 1) throw Error("FocusProbeOptions.max_frames must be >= 1");
  if (roi.width < 0 || roi.height < 0) throw Error("FocusProbeOptions.roi must have a non-negative size");
  frame_check.validate();
  if (max_reacquisitions < 0) throw Error("FocusProbeOptions.max_reacquisitions must be >= 0");
  if (!(max_noise_share > 0 && max_noise_share <= 1))
    throw Error("FocusProbeOptions.max_noise_share must be in (0, 1]");
  if (!(target_noise_share > 0 && target_noise_share <= max_noise_share))
    throw Error("FocusProbeOptions.target_noise_share must be in (0, max_noise_share]");
  if (!(min_signal_sigmas >= 0) || !std::isfinite(min_signal_sigmas))
    throw Error("FocusProbeOptions.min_signal_sigmas must be >= 0 (0: not checked)");
  if (slowest_scan_speed < 1 || slowest_scan_speed > 8)
    throw Error("FocusProbeOptions.slowest_scan_speed must be in 1..8");
}

Status acquireTextured(Microscope& microscope, const FrameCheckOptions& check, int max_reacquisitions,
                       Frame* frame, int* lost_frames, bool* lost_texture) {
  *lost_texture = false;
  std::string why;
  for (int attempt = 0; attempt <= max_reacquisitions; ++attempt) {
    const Status s = microscope.acquire(frame);
    if (!s) return s;
    if (!frameLost(asMat(frame->image), check, &why)) return Status::ok();
    ++*lost_frames;
  }
  *lost_texture = true;
  return Status(StatusCode::kNumericalFailure, why + " at frame " + std::to_string(frame->index) + ", " +
                                                   std::to_string(max_reacquisitions + 1) +
                                                   " frames in a row");
}

AutofocusStop acquireFailureStop(const Microscope& microscope, const Status& status) {
  const auto* moving = dynamic_cast<const MovingSampleMicroscope*>(&microscope);
  // A stop on request is no fault: the run ends as the operator (or a tool's interrupt) asked.
  if (status.code() == StatusCode::kStopped) return AutofocusStop::kStopped;
  if (moving && !moving->stageStatus().isOk())
    return moving->stageStatus().code() == StatusCode::kStopped ? AutofocusStop::kStopped
                                                                : AutofocusStop::kStageFault;
  return status.code() == StatusCode::kTimeout ? AutofocusStop::kFrameTimeout : AutofocusStop::kAcquireFailed;
}

FocusProbe::FocusProbe(Microscope& microscope, const FocusProbeOptions& options)
    : microscope_(microscope),
      options_(options),
      initial_speed_(microscope.scanSpeed()),
      initial_wd_(microscope.workingDistance()),
      last_good_wd_(microscope.workingDistance()) {
  options_.validate();
  trace_.reserve(static_cast<size_t>(options_.max_frames));
}

double FocusProbe::clamp(double wd) const {
  const MicroscopeLimits& l = microscope_.limits();
  return std::min(std::max(wd, l.working_distance_min), l.working_distance_max);
}

Status FocusProbe::measureAt(double wd, double* sharpness_out) {
  const double target = clamp(wd);
  if (target != microscope_.workingDistance()) {
    const Status s = microscope_.setWorkingDistance(target);
    if (!s) {
      fault_ = AutofocusStop::kSetFailed;
      return s;
    }
  }
  bool rescan = true;
  while (rescan) {
    bool lost_texture = false;
    const Status s = acquireTextured(microscope_, options_.frame_check, options_.max_reacquisitions, &frame_,
                                     &lost_frames_, &lost_texture);
    if (!s) {
      fault_ = lost_texture ? AutofocusStop::kLostTexture : acquireFailureStop(microscope_, s);
      return s;
    }
    ++frames_;
    rescan = false;
    if (!speed_chosen_)
      if (const Status c = chooseScanSpeed(&rescan); !c) return c;
  }
  double g;
  try {
    g = options_.measure == SharpnessMeasure::kNormalizedVariance
            ? normalizedVariance(frame_.image, options_.roi)
            : sharpness(options_.measure, asMat(frame_.image), options_.roi);
  } catch (const Error& e) {
    // An empty frame or a region outside it: a fault like any other, so the caller restores the last good
    // working distance instead of unwinding past it.
    fault_ = AutofocusStop::kNumericalFailure;
    return Status(StatusCode::kNumericalFailure, e.what());
  }
  if (!std::isfinite(g)) {
    fault_ = AutofocusStop::kNumericalFailure;
    return Status(StatusCode::kNumericalFailure, "sharpness is not finite");
  }
  if (options_.min_signal_sigmas > 0 && options_.measure == SharpnessMeasure::kNormalizedVariance) {
    log_noise_sum_ += predictedLogNoise(asMat(frame_.image));
    ++log_noise_count_;
  }
  // The frame's own record of the setting is the truth (a device may round it).
  const double used = frame_.working_distance > 0 ? frame_.working_distance : target;
  last_good_wd_ = microscope_.workingDistance();
  FocusSample sample;
  sample.frame = frames_ - 1;
  sample.timestamp = frame_.timestamp;
  sample.scan_start = frame_.scan_start;
  sample.working_distance = used;
  sample.sharpness = g;
  sample.estimate = used;
  trace_.push_back(sample);
  if (trace_.size() == 1 || g > trace_[best_].sharpness) best_ = trace_.size() - 1;
  if (sharpness_out) *sharpness_out = g;
  return Status::ok();
}

namespace {

// A frame's grey-level variance and its noise estimated from itself, over the measured region.
struct FrameNoise {
  double variance = 0, noise = 0;
  double pixels = 0;
};
FrameNoise frameNoise(const cv::Mat& image, const cv::Rect& region) {
  const cv::Rect roi = region.area() > 0 ? region & cv::Rect(0, 0, image.cols, image.rows)
                                         : cv::Rect(0, 0, image.cols, image.rows);
  cv::Scalar mean, stddev;
  cv::meanStdDev(image(roi), mean, stddev);
  FrameNoise f;
  f.variance = stddev[0] * stddev[0];
  f.noise = frameNoiseStdSingle(image, roi);  // throws semvs::Error for a region below 3x3
  f.pixels = static_cast<double>(roi.area());
  return f;
}

}  // namespace

double FocusProbe::predictedLogNoise(const cv::Mat& image) const {
  const FrameNoise f = frameNoise(image, options_.roi);
  if (!(f.variance > 0)) return 0;
  const double n2 = f.noise * f.noise, s2 = std::max(f.variance - n2, 0.0);
  return std::sqrt((2 * n2 * n2 + 4 * n2 * s2) / f.pixels) / f.variance;
}

bool FocusProbe::noFocusSignal() const {
  if (log_noise_count_ < 3 || trace_.size() < 3) return false;
  double lo = HUGE_VAL, hi = -HUGE_VAL;
  for (const FocusSample& s : trace_) {
    if (!(s.sharpness > 0)) return false;
    lo = std::min(lo, std::log(s.sharpness)), hi = std::max(hi, std::log(s.sharpness));
  }
  return hi - lo < options_.min_signal_sigmas * log_noise_sum_ / log_noise_count_;
}

Status FocusProbe::chooseScanSpeed(bool* rescan) {
  speed_chosen_ = true;
  *rescan = false;
  FrameNoise f;
  try {
    f = frameNoise(asMat(frame_.image), options_.roi);
  } catch (const Error& e) {
    fault_ = AutofocusStop::kNumericalFailure;
    return Status(StatusCode::kNumericalFailure, e.what());
  }
  const double variance = f.variance, noise = f.noise;
  noise_share_ = variance > 0 ? std::min(1.0, noise * noise / variance) : 1.0;
  const int speed = microscope_.scanSpeed();
  // A budget of one frame leaves none to scan again.
  if (!options_.adapt_scan_speed || noise_share_ <= options_.max_noise_share ||
      speed >= options_.slowest_scan_speed || frames_ >= options_.max_frames)
    return Status::ok();
  // The texture's variance is what the noise's is not; the slower speed's noise variance is predicted from
  // the frame times, the device's own account of its dwell.
  const double texture = std::max(variance - noise * noise, 0.0);
  const double frame_time = microscope_.frameTime();
  double previous_time = frame_time;
  int chosen = speed;
  for (int v = speed + 1; v <= options_.slowest_scan_speed; ++v) {
    const Status st = microscope_.setScanSpeed(v);
    if (st.code() == StatusCode::kNotSupported) break;
    if (!st) {
      fault_ = AutofocusStop::kSetFailed;
      return st;
    }
    // A device whose frame time does not grow with the speed number says nothing of its dwell: no slower
    // speed can be predicted to help, so the search keeps the last one that did.
    if (!(microscope_.frameTime() > previous_time)) break;
    previous_time = microscope_.frameTime();
    chosen = v;
    const double predicted = noise * noise * frame_time / previous_time;
    if (predicted <= options_.target_noise_share * (texture + predicted)) break;
  }
  if (microscope_.scanSpeed() != chosen)
    if (const Status st = microscope_.setScanSpeed(chosen); !st) {
      fault_ = AutofocusStop::kSetFailed;
      return st;
    }
  if (chosen == speed) return Status::ok();
  // The frame at the first speed is no measurement of the search's (another noise floor): scanned again.
  *rescan = true;
  return Status::ok();
}

void FocusProbe::restoreScanSpeed(AutofocusResult* r) {
  r->scan_speed = microscope_.scanSpeed();
  r->initial_scan_speed = initial_speed_;
  r->noise_share = noise_share_;
  if (r->scan_speed != initial_speed_) {
    const Status st = microscope_.setScanSpeed(initial_speed_);
    if (!st && r->status.isOk()) r->status = st;
  }
}

void FocusProbe::setEstimate(double estimate) {
  if (!trace_.empty()) trace_.back().estimate = estimate;
}

AutofocusResult FocusProbe::baseResult() const {
  AutofocusResult r;
  r.frames_used = frames_;
  r.lost_frames = lost_frames_;
  r.trace = trace_;
  r.sharpness = trace_.empty() ? 0.0 : trace_[best_].sharpness;
  return r;
}

AutofocusResult FocusProbe::finish(double estimate, AutofocusStop stop, bool converged) {
  AutofocusResult r = baseResult();
  if (converged && noFocusSignal()) {
    // Nothing the frames show tells the focus: no estimate to leave set, the start is set back.
    converged = false;
    stop = AutofocusStop::kNoFocusSignal;
    estimate = initial_wd_;
  }
  const double target = clamp(estimate);
  const Status s =
      target == microscope_.workingDistance() ? Status::ok() : microscope_.setWorkingDistance(target);
  if (!s) {
    fault_ = AutofocusStop::kSetFailed;
    return fail(s);
  }
  r.working_distance = target;
  r.stop = stop;
  r.converged = converged;
  restoreScanSpeed(&r);
  return r;
}

AutofocusResult FocusProbe::fail(const Status& status) {
  AutofocusResult r = baseResult();
  r.stop = fault_;
  r.status = status;
  r.converged = false;
  // Put back the last setting a good frame was scanned at. If the device still refuses, say so: the
  // setting is then whatever the device kept.
  const Status back = microscope_.workingDistance() == last_good_wd_
                          ? Status::ok()
                          : microscope_.setWorkingDistance(last_good_wd_);
  r.restored = back.isOk() && microscope_.workingDistance() == last_good_wd_;
  r.working_distance = microscope_.workingDistance();
  restoreScanSpeed(&r);
  return r;
}

}  // namespace semvs
