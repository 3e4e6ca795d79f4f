#pragma once
// Reading the files a user names: only regular files, each with a size limit, so that a FIFO does not block
// a tool forever, /dev/zero does not fill the memory and a directory is not read as text. Every failure is
// one semvs::Error line that names the file and what was expected.

#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <mutex>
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

// Width and height from an image header: PNG (IHDR), PNM, BMP, JPEG (the first SOF marker) and TIFF
// (ImageWidth and ImageLength of the first IFD, the image OpenCV decodes); false for other formats and for a
// header that does not give them.
bool imageHeaderSize(const std::string& bytes, std::uint64_t* width, std::uint64_t* height);

// An image file decoded by OpenCV (cv::imdecode flags), after readInputFile and a check of the header: a
// format whose header size is not read above, a header that says more than max_pixels, a truncated PNG or
// JPEG, data OpenCV cannot decode, and data the decoder complains about (libjpeg's "Corrupt JPEG data:
// ...", libpng's warnings but those on colour profiles) all give one semvs::Error line naming the file.
// Never an empty Mat, and nothing of the decoders on stderr: during the decode fd 2 is redirected to a
// temporary file (read back into the message) under stderrLock(). That redirection is process-wide: a
// thread that writes to stderr while another decodes must hold stderrLock(), or its line is captured
// (and taken for the decoder's complaint).
cv::Mat readInputImage(const std::string& path, int flags, const std::string& what,
                       std::uint64_t max_pixels = kMaxInputImagePixels);

// Held by readInputImage while it redirects stderr; hold it to write to stderr from another thread.
std::mutex& stderrLock();
}  // namespace semvs
