// Fuzzes readDeviceConfig (src/devices/plugin.cpp), what every tool does with `--device-config CONFIG.yaml`
// before a plugin sees it: a regular file within the size limit, one YAML document, no key twice. A bad file
// must be refused with semvs::UsageError (one line naming the file); anything else is a finding.
#include "fuzz_support.hpp"

#include "semvs/devices/plugin.hpp"
#include "semvs/io/usage_error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "devices.yaml");
  try {
    const YAML::Node config = semvs::readDeviceConfig(path);
    // What a plugin reads first (the gRPC example: address and deadlines; the simulated one: scene).
    if (config.IsMap())
      for (const auto& entry : config) (void)entry.first.Scalar();
  } catch (const semvs::UsageError& e) {
    semvs::fuzz::checkRefusal(e.what(), path);
  }
  return 0;
}
