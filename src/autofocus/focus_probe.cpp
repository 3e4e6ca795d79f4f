#include "semvs/autofocus/focus_probe.hpp"

#include "semvs/devices/sample_motion.hpp"
#include "semvs/features/sharpness.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace semvs {

void FocusProbeOptions::validate() const {
  if (max_frames < 1) throw Error("FocusProbeOptions.max_frames must be >= 1");
  if (roi.width < 0 || roi.height < 0) throw Error("FocusProbeOptions.roi must have a non-negative size");
  frame_check.validate();
  if (max_reacquisitions < 0) throw Error("FocusProbeOptions.max_reacquisitions must be >= 0");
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
    : microscope_(microscope), options_(options), last_good_wd_(microscope.workingDistance()) {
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
  bool lost_texture = false;
  const Status s = acquireTextured(microscope_, options_.frame_check, options_.max_reacquisitions, &frame_,
                                   &lost_frames_, &lost_texture);
  if (!s) {
    fault_ = lost_texture ? AutofocusStop::kLostTexture : acquireFailureStop(microscope_, s);
    return s;
  }
  ++frames_;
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
  // The frame's own record of the setting is the truth (a device may round it).
  const double used = frame_.working_distance > 0 ? frame_.working_distance : target;
  last_good_wd_ = microscope_.workingDistance();
  FocusSample sample;
  sample.frame = frames_ - 1;
  sample.timestamp = frame_.timestamp;
  sample.working_distance = used;
  sample.sharpness = g;
  sample.estimate = used;
  trace_.push_back(sample);
  if (trace_.size() == 1 || g > trace_[best_].sharpness) best_ = trace_.size() - 1;
  if (sharpness_out) *sharpness_out = g;
  return Status::ok();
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
  return r;
}

}  // namespace semvs
