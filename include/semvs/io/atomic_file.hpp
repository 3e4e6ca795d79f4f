#pragma once
// Writes that never leave a half-written file: write a temporary file beside the target, then rename.
// On failure the previous file (if any) is untouched and semvs::Error names the path. An existing target
// that is not a regular file (a device, a FIFO, a directory) is refused with semvs::UsageError, never
// replaced; a symlink is written through. A run with several outputs uses io/output_set.hpp, which commits
// them all or none.

#include <opencv2/core/mat.hpp>

#include <string>

namespace semvs {

void writeFileAtomically(const std::string& path, const std::string& content);
// Image format from the extension (.png, .pgm, .tif ...), through OpenCV.
void writeImageAtomically(const std::string& path, const cv::Mat& image);
// The bytes of the image file writeImageAtomically(path, image) writes.
std::string encodeImage(const std::string& path, const cv::Mat& image);
// Creates the directory and its parents if missing; throws semvs::Error naming it on failure.
void ensureDirectory(const std::string& path);

}  // namespace semvs
