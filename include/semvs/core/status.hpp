#pragma once
// Typed outcomes of device and numerical operations. Devices return a Status instead of throwing, so a
// control loop can stop the stage and report; misuse of the API (bad arguments, bad files) throws
// semvs::Error instead.

#include "semvs/core/echo.hpp"

#include <stdexcept>
#include <string>

namespace semvs {

// Codes follow the SmarPod vendor API where one exists, so a lab's driver can map them one to one.
enum class StatusCode {
  kOk = 0,
  kNotReferenced,        // the stage has not been referenced since power-up
  kPoseUnreachable,      // the target pose is outside the workspace (checked before anything moves)
  kEndstopReached,       // a positioner hit an end stop during motion
  kBusy,                 // the device is executing another command
  kCommandOverridden,    // a newer command replaced this one
  kTimeout,              // the device did not answer (or deliver a frame) in time
  kCommunicationFailed,  // the link to the device failed
  kInvalidArgument,      // a value outside the device's limits or otherwise malformed
  kNotSupported,         // the device cannot do this
  kStopped,              // the operation was stopped on request
  kNumericalFailure,     // a solver or a control law could not produce a valid result
};

const char* toString(StatusCode code);

class Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}
  static Status ok() { return Status(); }

  bool isOk() const { return code_ == StatusCode::kOk; }
  explicit operator bool() const { return isOk(); }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "pose unreachable: z = 4.0e-3 m is outside [-3.0e-3, 3.0e-3]"
  std::string toString() const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

// Thrown on misuse: a bad argument, file, key or option. The message is one line naming the input and
// what was expected; the command-line tools print it as is. A path, key or parser text in it may carry a
// newline or a carriage return from the input: they become spaces here (oneLine), so that no message can
// break into lines or overwrite the terminal's line, whatever its parts held.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(oneLine(what)) {}
};

}  // namespace semvs
