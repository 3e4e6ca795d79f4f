#pragma once
// One image from a microscope with what the loop needs to interpret it.

#include <visp3/core/vpImage.h>

#include <cstdint>

namespace semvs {

struct Frame {
  vpImage<unsigned char> image;  // 8-bit, always filled
  vpImage<uint16_t> image16;     // 16-bit, filled only where the device gives it (else empty)
  double timestamp = 0;          // seconds, the Clock's time at the end of the scan
  double scan_start = 0;         // seconds, the Clock's time at the start of the scan
  uint64_t index = 0;            // frame counter since the device was opened
  double working_distance = 0;   // metres, the focus setting during the scan
  double magnification = 0;
  int scan_speed = 0;     // 1 .. 8 (Zeiss convention)
  double pixel_size = 0;  // metres per pixel on the sample, along x (1 / px)
};

}  // namespace semvs
