// Fuzzes the image path of semvs-calibrate: decoding a view (detectPatternInFile, src/calibration/
// pattern_detection.cpp) and finding the project's 9 x 7 chessboard and a 4 x 3 circle grid in it. The tool
// keeps any exception a view throws as that view's reason, so std::exception is expected; a crash, a hang or
// a sanitizer report is a finding.
#include "fuzz_support.hpp"

#include "semvs/calibration/pattern_detection.hpp"

#include <cstdlib>
#include <exception>

// OpenCV reads its decoder limits once, when it is loaded: so the limits go into the environment and the
// program starts again. 256 x 256 pixels keep one detection in milliseconds; a larger image is refused by the
// decoder, which is itself a path worth fuzzing.
extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** argv) {
  if (std::getenv("OPENCV_IO_MAX_IMAGE_PIXELS") == nullptr) {
    ::setenv("OPENCV_IO_MAX_IMAGE_WIDTH", "256", 1);
    ::setenv("OPENCV_IO_MAX_IMAGE_HEIGHT", "256", 1);
    ::setenv("OPENCV_IO_MAX_IMAGE_PIXELS", "65536", 1);
    ::execv("/proc/self/exe", *argv);
    std::abort();  // execv returns only on failure
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "view.img");
  semvs::PatternSpec chessboard;  // the project's rig: 9 x 7 inner corners
  chessboard.spacing = 5e-6;
  semvs::PatternSpec circles;
  circles.type = semvs::PatternSpec::Type::kCircles;
  circles.cols = 4;
  circles.rows = 3;
  circles.spacing = 5e-6;
  for (const semvs::PatternSpec& spec : {chessboard, circles}) {
    try {
      const semvs::PatternDetection d = semvs::detectPatternInFile(path, spec);
      if (d.found && d.points.size() != static_cast<std::size_t>(spec.cols) * spec.rows) __builtin_trap();
    } catch (const std::exception&) {
    }
  }
  return 0;
}
