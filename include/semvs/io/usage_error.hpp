#pragma once
// A usage error: the command line asks for something the tool must refuse before it starts (an output that
// is an input, a target that is not a regular file, an argument outside the device's range). The tools exit
// 2 for it (apps/common/cli.hpp), 1 for any other semvs::Error.

#include "semvs/core/status.hpp"

#include <string>

namespace semvs {

class UsageError : public Error {
 public:
  explicit UsageError(const std::string& what) : Error(what) {}
};

}  // namespace semvs
