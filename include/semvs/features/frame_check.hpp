#pragma once
// Whether a frame can be measured at all: a blank frame (beam blanked, detector off) or a saturated one
// holds no texture, so every feature or sharpness computed on it is meaningless. The servo and every
// autofocus method share this one test.

#include <opencv2/core/mat.hpp>

#include <string>

namespace semvs {

struct FrameCheckOptions {
  double min_std = 2.0;             // grey levels: a flatter frame is blank
  double saturated_fraction = 0.5;  // fraction of pixels at 255 (or at 0) that makes a frame lost
  void validate() const;            // throws semvs::Error naming the bad field
};

// The check for focus searches. Far from focus a sample's frame is smooth (a noiseless frame 60 DOF out has a
// grey-level std below 2) but it is still a measurement, the one that says which way to go; a blanked beam
// gives black (the pixels-at-0 rule). Only a frame flatter than half a grey level (the 8-bit step) is blank.
FrameCheckOptions focusSearchFrameCheck();

// True (and *why says "blank frame (...)" or "saturated frame (...)") when an 8-bit frame holds no texture;
// an empty frame or one of another type is lost too. Looks at every 4th pixel of every 4th row.
bool frameLost(const cv::Mat& image, const FrameCheckOptions& options, std::string* why);

}  // namespace semvs
