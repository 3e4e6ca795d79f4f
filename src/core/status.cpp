#include "semvs/core/status.hpp"
#include "semvs/core/echo.hpp"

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

std::string echoed(const std::string& value, size_t max_chars) {
  size_t end = value.size();
  if (end > max_chars) {
    end = max_chars;
    while (end > 0 && (static_cast<unsigned char>(value[end]) & 0xC0) == 0x80) --end;  // inside a character
  }
  const std::string out = oneLine(value.substr(0, end));
  return end < value.size() ? out + "..." : out;
}

std::string oneLine(std::string text) {
  for (char& c : text)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = ' ';
  return text;
}

}  // namespace semvs
