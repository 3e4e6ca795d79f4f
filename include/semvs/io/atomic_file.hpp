#pragma once
// Writes that never leave a half-written file: write a temporary file beside the target, then rename.
// On failure the previous file (if any) is untouched and semvs::Error names the path.

#include <opencv2/core/mat.hpp>

#include <string>

namespace semvs {

void writeFileAtomically(const std::string& path, const std::string& content);
// Image format from the extension (.png, .pgm, .tif ...), through OpenCV.
void writeImageAtomically(const std::string& path, const cv::Mat& image);
// Creates the directory and its parents if missing; throws semvs::Error naming it on failure.
void ensureDirectory(const std::string& path);

}  // namespace semvs
