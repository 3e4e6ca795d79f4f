#include "semvs/io/input_file.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cctype>
#include <cerrno>
#include <cstring>

namespace semvs {

namespace {

std::string mebibytes(std::uintmax_t bytes) {
  return std::to_string(bytes >> 20) + " MiB";
}

// Why a stat result is not a readable regular file of at most max_bytes, or "" if it is.
std::string refusal(const struct stat& st, std::uintmax_t max_bytes, const std::string& what) {
  if (S_ISDIR(st.st_mode)) return "is a directory, expected a " + what + " file";
  if (S_ISFIFO(st.st_mode)) return "is a FIFO (named pipe), expected a regular " + what + " file";
  if (S_ISCHR(st.st_mode) || S_ISBLK(st.st_mode)) return "is a device, expected a regular " + what + " file";
  if (S_ISSOCK(st.st_mode)) return "is a socket, expected a regular " + what + " file";
  if (!S_ISREG(st.st_mode)) return "is not a regular file, expected a " + what + " file";
  if (static_cast<std::uintmax_t>(st.st_size) > max_bytes)
    return "is " + std::to_string(st.st_size) + " bytes, more than the " + mebibytes(max_bytes) +
           " allowed for a " + what + " file";
  return "";
}

[[noreturn]] void failOpen(const std::string& path, const std::string& what, int err) {
  if (err == ENOENT) throw Error(path + ": " + what + " file not found");
  throw Error(path + ": cannot open the " + what + " file (" + std::strerror(err) + ")");
}

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

std::uint32_t bigEndian32(const std::string& b, size_t at) {
  return (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at])) << 24) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 1])) << 16) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 2])) << 8) |
         static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 3]));
}

std::uint32_t littleEndian32(const std::string& b, size_t at) {
  return static_cast<std::uint32_t>(static_cast<unsigned char>(b[at])) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 1])) << 8) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 2])) << 16) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 3])) << 24);
}

bool isPng(const std::string& b) {
  return b.size() >= 8 && b.compare(0, 8, "\x89PNG\r\n\x1a\n", 8) == 0;
}

// A PNG's chunks, walked by their lengths up to IEND: false if the file ends first (truncated). Decoding a
// truncated PNG makes libpng print on stderr; this check keeps that from happening.
bool pngIsComplete(const std::string& b) {
  size_t at = 8;
  while (at + 12 <= b.size()) {
    const std::uint64_t length = bigEndian32(b, at);
    const bool end = b.compare(at + 4, 4, "IEND") == 0;
    at += 12 + length;
    if (at > b.size()) return false;
    if (end) return true;
  }
  return false;
}

// Next whitespace-separated token of a PNM header, skipping # comments.
bool pnmToken(const std::string& b, size_t* at, std::uint64_t* value) {
  while (*at < b.size()) {
    if (b[*at] == '#') {
      while (*at < b.size() && b[*at] != '\n') ++*at;
    } else if (std::isspace(static_cast<unsigned char>(b[*at]))) {
      ++*at;
    } else {
      break;
    }
  }
  size_t digits = 0;
  *value = 0;
  while (*at < b.size() && std::isdigit(static_cast<unsigned char>(b[*at])) && digits < 12) {
    *value = *value * 10 + static_cast<std::uint64_t>(b[*at] - '0');
    ++*at, ++digits;
  }
  return digits > 0;
}

}  // namespace

void checkInputFile(const std::string& path, std::uintmax_t max_bytes, const std::string& what) {
  if (path.empty()) throw Error("expected the path of a " + what + " file, got an empty string");
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) failOpen(path, what, errno);
  const std::string why = refusal(st, max_bytes, what);
  if (!why.empty()) throw Error(path + ": " + why);
  if (::access(path.c_str(), R_OK) != 0) failOpen(path, what, errno);
}

std::string readInputFile(const std::string& path, std::uintmax_t max_bytes, const std::string& what) {
  if (path.empty()) throw Error("expected the path of a " + what + " file, got an empty string");
  // O_NONBLOCK: opening a FIFO would otherwise wait for a writer; the fstat below then refuses it.
  const Fd fd(::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC));
  if (fd.get() < 0) failOpen(path, what, errno);
  struct stat st;
  if (::fstat(fd.get(), &st) != 0) failOpen(path, what, errno);
  const std::string why = refusal(st, max_bytes, what);
  if (!why.empty()) throw Error(path + ": " + why);
  std::string content;
  content.reserve(static_cast<size_t>(st.st_size));
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd.get(), buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw Error(path + ": cannot read the " + what + " file (" + std::strerror(errno) + ")");
    }
    if (n == 0) break;
    content.append(buf, static_cast<size_t>(n));
    // The file may grow while it is read (a log being written): the limit holds for what is read too.
    if (content.size() > max_bytes)
      throw Error(path + ": more than the " + mebibytes(max_bytes) + " allowed for a " + what + " file");
  }
  return content;
}

bool imageHeaderSize(const std::string& b, std::uint64_t* width, std::uint64_t* height) {
  if (isPng(b)) {
    if (b.size() < 24 || b.compare(12, 4, "IHDR") != 0) return false;
    *width = bigEndian32(b, 16);
    *height = bigEndian32(b, 20);
    return true;
  }
  if (b.size() >= 2 && b[0] == 'P' && b[1] >= '1' && b[1] <= '6') {
    size_t at = 2;
    return pnmToken(b, &at, width) && pnmToken(b, &at, height);
  }
  if (b.size() >= 26 && b[0] == 'B' && b[1] == 'M') {
    *width = littleEndian32(b, 18);
    const std::int32_t h = static_cast<std::int32_t>(littleEndian32(b, 22));  // negative: top-down rows
    *height = static_cast<std::uint64_t>(h < 0 ? -static_cast<std::int64_t>(h) : h);
    return true;
  }
  return false;
}

cv::Mat readInputImage(const std::string& path, int flags, const std::string& what,
                       std::uint64_t max_pixels) {
  const std::string bytes = readInputFile(path, kMaxImageFileBytes, what);
  std::uint64_t w = 0, h = 0;
  if (imageHeaderSize(bytes, &w, &h) && (w == 0 || h == 0 || w * h > max_pixels))
    throw Error(path + ": the " + what + " header says " + std::to_string(w) + " x " + std::to_string(h) +
                " pixels, expected at least 1 x 1 and at most " + std::to_string(max_pixels) + " pixels");
  if (isPng(bytes) && !pngIsComplete(bytes))
    throw Error(path + ": truncated PNG (the file ends before its last chunk), expected a complete " + what +
                " file");
  cv::Mat img;
  try {
    const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
    img = cv::imdecode(raw, flags);
  } catch (const cv::Exception&) {
    img.release();  // OpenCV's own pixel limit, or a decoder that throws: reported below in one line
  }
  if (img.empty())
    throw Error(path +
                ": not an image OpenCV can decode (corrupt, or not PNG, PGM, TIFF, JPEG...), expected "
                "the " +
                what);
  if (static_cast<std::uint64_t>(img.total()) > max_pixels)
    throw Error(path + ": " + std::to_string(img.cols) + " x " + std::to_string(img.rows) +
                " pixels, more than " + std::to_string(max_pixels) + " allowed for a " + what);
  return img;
}

}  // namespace semvs
