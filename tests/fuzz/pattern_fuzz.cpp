// Fuzzes the calibration pattern loader (loadPatternSpec, src/io/pattern_spec.cpp) and what the
// tools do next with a pattern that loads: its model points. A bad file must be rejected with semvs::Error.
#include "fuzz_support.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/pattern_spec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "pattern.yaml");
  try {
    const semvs::PatternSpec spec = semvs::loadPatternSpec(path);
    spec.validate();
    if (semvs::patternPoints(spec).size() != static_cast<std::size_t>(spec.cols) * spec.rows)
      __builtin_trap();
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), path);
  }
  return 0;
}
