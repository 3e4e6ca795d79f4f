#include "semvs/autofocus/autofocus_result.hpp"

#include <cstdio>
#include <string>

namespace semvs {

const char* toString(AutofocusStop stop) {
  switch (stop) {
    case AutofocusStop::kConverged:
      return "converged";
    case AutofocusStop::kFinished:
      return "finished";
    case AutofocusStop::kFrameBudget:
      return "frame budget exhausted";
    case AutofocusStop::kFrameTimeout:
      return "frame timeout";
    case AutofocusStop::kAcquireFailed:
      return "acquisition failed";
    case AutofocusStop::kSetFailed:
      return "working distance refused";
    case AutofocusStop::kNumericalFailure:
      return "numerical failure";
    case AutofocusStop::kLostTexture:
      return "lost texture";
    case AutofocusStop::kStageFault:
      return "stage fault";
    case AutofocusStop::kStopped:
      return "stopped by request";
    case AutofocusStop::kNoFocusSignal:
      return "no focus signal";
  }
  return "?";
}

std::string AutofocusResult::summary() const {
  char buf[160];
  std::snprintf(buf, sizeof buf, "%s after %d frames at WD = %.6e m", toString(stop), frames_used,
                working_distance);
  std::string s = buf;
  if (!status.isOk()) s += ": " + status.toString();
  if (lost_frames > 0) s += " (" + std::to_string(lost_frames) + " blank or saturated frames discarded)";
  if (restored) s += " (last good working distance restored)";
  if (scan_speed != initial_scan_speed && initial_scan_speed > 0)
    s += " (scanned at speed " + std::to_string(scan_speed) + " for this sample, the microscope's " +
         std::to_string(initial_scan_speed) + " set back)";
  return s;
}

}  // namespace semvs
