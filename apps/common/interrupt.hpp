#pragma once
// Ctrl-C and SIGTERM in the tools (docs/outputs.md, "Interrupting a tool"). cli::run() installs the handlers.
// The first SIGINT or SIGTERM only sets a flag and wakes a watcher thread, which runs the actions registered
// with OnInterrupt: a device tool's stage.stop(), so that its loop ends with "stopped by request" at its
// next stage command (docs/stage.md, "Threads"). The tool then ends at its next checkInterrupted(), before
// any output is committed: the OutputSet removes its temporaries as the exception unwinds, cli::run() prints
// one line and returns 128 + the signal (130 for SIGINT, 143 for SIGTERM). A second signal ends the process
// at once, with the same exit code, after unlinking the temporaries (OutputSet::unlinkTemporariesNow()).
// The same signal again from the same process within 1 s is not a second signal but a copy of the first:
// timeout(1) signals the tool and then its process group.

#include "semvs/devices/forwarding_microscope.hpp"

#include <functional>
#include <stdexcept>
#include <string>

namespace semvs::cli {

// Idempotent. The watcher thread starts with the first call.
void installInterruptHandlers();
// The signal that came first (SIGINT, SIGTERM), 0 if none came.
int interruptSignal();
inline bool interrupted() {
  return interruptSignal() != 0;
}

// What ends a tool that was interrupted; cli::run() turns it into the one line and the exit code.
class Interrupted : public std::runtime_error {
 public:
  explicit Interrupted(const std::string& what) : std::runtime_error(what) {}
};
// Throws Interrupted with `what` (what the tool was doing, the loop's stop reason) if a signal came.
void checkInterrupted(const std::string& what);

// What a frame source answers once a signal came: StatusCode::kStopped, "interrupted by SIGINT".
Status interruptedStatus();

// Runs `action` on the watcher thread when the first signal comes, while this object lives. If a signal
// already came, the constructor throws Interrupted instead (the action would run on the tool's own thread).
class OnInterrupt {
 public:
  OnInterrupt(const std::string& what, std::function<void()> action);
  ~OnInterrupt();
  OnInterrupt(const OnInterrupt&) = delete;
  OnInterrupt& operator=(const OnInterrupt&) = delete;

 private:
  int id_;
};

// The cancel token of loops that command no stage (a static autofocus): once a signal came, acquire()
// answers StatusCode::kStopped ("interrupted by SIGINT") without scanning, so the loop ends with "stopped by
// request" at its next frame. Everything else is forwarded (a run that ends still sets its working distance
// back).
class InterruptibleMicroscope : public ForwardingMicroscope {
 public:
  using ForwardingMicroscope::ForwardingMicroscope;
  Status acquire(Frame* frame) override;
};

// "SIGINT", "SIGTERM" (else "signal N").
std::string signalName(int sig);

}  // namespace semvs::cli
