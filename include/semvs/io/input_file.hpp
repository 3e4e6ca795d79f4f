#pragma once
// Reading the files a user names: only regular files, each with a size limit, so that a FIFO does not block
// a tool forever, /dev/zero does not fill the memory and a directory is not read as text. Every failure is
// one semvs::Error line that names the file and what was expected.

#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <string>

namespace semvs {

// Size limits by kind of file. Text files (scene, pattern, calibration, poses) are a few kB; images are
// bounded by pixels (kMaxInputImagePixels) and by bytes (an uncompressed 16-bit image of that many pixels).
constexpr std::uintmax_t kMaxTextFileBytes = 16u << 20;   // 16 MiB
constexpr std::uint64_t kMaxInputImagePixels = 1u << 26;  // 67 Mpixels, e.g. 8192 x 8192
constexpr std::uintmax_t kMaxImageFileBytes = 2 * kMaxInputImagePixels + (1u << 20);

// Throws semvs::Error "PATH: WHAT file not found", "... is a directory", "... is a FIFO (named pipe)",
// "... is a character device", "... is larger than N MiB" unless PATH is a regular file of at most
// max_bytes. `what` names the kind of file ("scene", "pattern", "image").
void checkInputFile(const std::string& path, std::uintmax_t max_bytes, const std::string& what);

// The whole content of a regular file of at most max_bytes, with the checks of checkInputFile made on the
// opened file itself (a FIFO is opened without blocking and refused).
std::string readInputFile(const std::string& path, std::uintmax_t max_bytes, const std::string& what);

// Width and height from an image header (PNG, PNM, TIFF, JPEG and BMP are read; false for other formats).
bool imageHeaderSize(const std::string& bytes, std::uint64_t* width, std::uint64_t* height);

// An image file decoded by OpenCV (cv::imdecode flags), after readInputFile and a check of the header: a
// header that says more than max_pixels, a truncated PNG or data OpenCV cannot decode all give one
// semvs::Error line naming the file. Never an empty Mat.
cv::Mat readInputImage(const std::string& path, int flags, const std::string& what,
                       std::uint64_t max_pixels = kMaxInputImagePixels);

}  // namespace semvs
