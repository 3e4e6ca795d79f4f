#pragma once
// What every autofocus method returns: how many frames it used, where it left the focus, and why it stopped.

#include "semvs/core/status.hpp"

#include <string>
#include <vector>

namespace semvs {

enum class AutofocusStop {
  kConverged,         // the method's own convergence test passed
  kFinished,          // a fixed-length method (the sweep) or a dynamic run went through all its frames
  kFrameBudget,       // the frame budget ran out before convergence
  kFrameTimeout,      // acquire() answered kTimeout
  kAcquireFailed,     // acquire() failed otherwise
  kSetFailed,         // setWorkingDistance() was refused or failed
  kNumericalFailure,  // the sharpness was not finite or the model fit was degenerate
  kLostTexture,       // frame after frame blank or saturated (beyond the re-acquisitions allowed)
  kStageFault,        // a stage command of the run failed (a moving sample: sample_motion.hpp)
  kStopped,           // stop() came from another thread (an operator, a tool's interrupt): kStopped
  kNoFocusSignal,     // the sharpness does not change with the working distance above its noise
};
const char* toString(AutofocusStop stop);

// One frame of an autofocus run.
struct FocusSample {
  int frame = 0;                // 0-based frame counter within the run
  double timestamp = 0;         // seconds, the frame's timestamp (the end of its scan)
  double scan_start = 0;        // seconds, the start of its scan
  double working_distance = 0;  // metres, the setting during the scan
  double sharpness = 0;         // the run's measure
  double estimate = 0;          // metres, the method's focus estimate after this frame
};

struct AutofocusResult {
  int frames_used = 0;
  double working_distance = 0;  // metres: the final estimate, left set on the microscope
  double sharpness = 0;         // best sharpness measured during the run
  bool converged = false;
  AutofocusStop stop = AutofocusStop::kFrameBudget;
  Status status;          // the device status that ended the run (ok unless it was a fault)
  bool restored = false;  // on a fault: the last good working distance was set back
  int lost_frames = 0;    // blank or saturated frames scanned and discarded (not in frames_used)
  // Static methods: the scan speed the search ran at (0: not known), and the share of the first frame's
  // grey-level variance that was noise (focus_probe.hpp); the microscope's own speed is set back at the end.
  int scan_speed = 0;
  int initial_scan_speed = 0;
  double noise_share = 0;
  std::vector<FocusSample> trace;

  // "converged after 11 frames at WD = 5.00123e-03 m" or "frame timeout after 4 frames: ..."; with " (scanned
  // at speed 8 for this sample, the microscope's 2 set back)" where the search slowed down.
  std::string summary() const;
};

}  // namespace semvs
