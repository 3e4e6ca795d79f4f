#include "semvs/core/status.hpp"

namespace semvs {

const char* toString(StatusCode code) {
  switch (code) {
    case StatusCode::kOk:
      return "ok";
    case StatusCode::kNotReferenced:
      return "not referenced";
    case StatusCode::kPoseUnreachable:
      return "pose unreachable";
    case StatusCode::kEndstopReached:
      return "endstop reached";
    case StatusCode::kBusy:
      return "busy";
    case StatusCode::kCommandOverridden:
      return "command overridden";
    case StatusCode::kTimeout:
      return "timeout";
    case StatusCode::kCommunicationFailed:
      return "communication failed";
    case StatusCode::kInvalidArgument:
      return "invalid argument";
    case StatusCode::kNotSupported:
      return "not supported";
    case StatusCode::kStopped:
      return "stopped";
    case StatusCode::kNumericalFailure:
      return "numerical failure";
  }
  return "unknown status";
}

std::string Status::toString() const {
  if (message_.empty()) return semvs::toString(code_);
  return std::string(semvs::toString(code_)) + ": " + message_;
}

}  // namespace semvs
