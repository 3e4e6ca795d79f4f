#include "semvs/io/input_file.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <sstream>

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

std::uint32_t bigEndian16(const std::string& b, size_t at) {
  return (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at])) << 8) |
         static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 1]));
}

bool isJpeg(const std::string& b) {
  return b.size() >= 3 && b.compare(0, 3, "\xff\xd8\xff", 3) == 0;
}

// The frame size of a JPEG from its first SOF marker (baseline, progressive, lossless, arithmetic: C0-CF but
// DHT C4, JPG C8 and DAC CC), walking the segments by their lengths; false when the scan (SOS) or the end
// comes first.
bool jpegSize(const std::string& b, std::uint64_t* width, std::uint64_t* height) {
  size_t at = 2;
  while (at + 4 <= b.size()) {
    if (static_cast<unsigned char>(b[at]) != 0xff) return false;
    const unsigned marker = static_cast<unsigned char>(b[at + 1]);
    if (marker == 0xff) {  // fill byte
      ++at;
      continue;
    }
    if (marker == 0x01 || (marker >= 0xd0 && marker <= 0xd7)) {  // no length: TEM, RSTn
      at += 2;
      continue;
    }
    if (marker == 0xda || marker == 0xd9) return false;  // SOS, EOI
    const size_t length = bigEndian16(b, at + 2);
    if (length < 2) return false;
    if (marker >= 0xc0 && marker <= 0xcf && marker != 0xc4 && marker != 0xc8 && marker != 0xcc) {
      if (at + 9 > b.size() || length < 7) return false;
      *height = bigEndian16(b, at + 5);
      *width = bigEndian16(b, at + 7);
      return true;
    }
    at += 2 + length;
  }
  return false;
}

// A JPEG's entropy-coded data stuffs every 0xff (ff 00) and has no markers but RSTn, so the end-of-image
// marker ff d9 after the first scan is where the data ends. Without it the file was cut, and libjpeg
// decodes it without a word (from memory), padding the missing rows with grey.
bool jpegIsComplete(const std::string& b) {
  size_t at = 2;
  while (at + 4 <= b.size() && static_cast<unsigned char>(b[at]) == 0xff) {
    const unsigned marker = static_cast<unsigned char>(b[at + 1]);
    if (marker == 0xff) {
      ++at;
      continue;
    }
    if (marker == 0x01 || (marker >= 0xd0 && marker <= 0xd7)) {
      at += 2;
      continue;
    }
    if (marker == 0xda) return b.find("\xff\xd9", at + 2) != std::string::npos;  // SOS
    at += 2 + bigEndian16(b, at + 2);
  }
  return false;
}

bool isTiff(const std::string& b) {
  return b.size() >= 8 && (b.compare(0, 4, "II*\0", 4) == 0 || b.compare(0, 4, "MM\0*", 4) == 0);
}

// ImageWidth (256) and ImageLength (257) of a TIFF's first IFD, the image OpenCV decodes; SHORT or LONG.
bool tiffSize(const std::string& b, std::uint64_t* width, std::uint64_t* height) {
  const bool little = b[0] == 'I';
  auto u16 = [&](size_t at) {
    return little ? static_cast<std::uint32_t>(static_cast<unsigned char>(b[at])) |
                        (static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 1])) << 8)
                  : bigEndian16(b, at);
  };
  auto u32 = [&](size_t at) { return little ? littleEndian32(b, at) : bigEndian32(b, at); };
  const std::uint64_t ifd = u32(4);
  if (ifd + 2 > b.size()) return false;
  const std::uint64_t entries = u16(ifd);
  if (ifd + 2 + 12 * entries > b.size()) return false;
  bool have_w = false, have_h = false;
  for (std::uint64_t k = 0; k < entries; ++k) {
    const size_t at = ifd + 2 + 12 * k;
    const std::uint32_t tag = u16(at), type = u16(at + 2), count = u32(at + 4);
    if ((tag != 256 && tag != 257) || count != 1) continue;
    if (type != 3 && type != 4) return false;
    const std::uint64_t v = type == 3 ? u16(at + 8) : u32(at + 8);  // a SHORT sits in the first two bytes
    (tag == 256 ? *width : *height) = v;
    (tag == 256 ? have_w : have_h) = true;
  }
  return have_w && have_h;
}

// libpng and libjpeg print their warnings themselves, with fprintf on stderr ("libpng warning: ...",
// "Corrupt JPEG data: premature end of data segment"), and OpenCV's imdecode has no way to hand them back.
// While an image is decoded, fd 2 points at a temporary file, so that the words can be read back and reworded
// into the tool's one line.
class CapturedStderr {
 public:
  CapturedStderr() : lock_(stderrLock()) {
    std::fflush(stderr);
    file_ = std::tmpfile();
    saved_ = file_ ? ::dup(2) : -1;
    if (saved_ >= 0 && ::dup2(::fileno(file_), 2) < 0) {
      ::close(saved_);
      saved_ = -1;
    }
  }
  ~CapturedStderr() { finish(); }
  CapturedStderr(const CapturedStderr&) = delete;
  CapturedStderr& operator=(const CapturedStderr&) = delete;

  // Restores fd 2 and returns what was printed (at most 4 kB of it).
  std::string finish() {
    std::string text;
    if (saved_ >= 0) {
      std::fflush(stderr);
      ::dup2(saved_, 2);
      ::close(saved_);
      saved_ = -1;
      std::rewind(file_);
      char buf[4096];
      text.assign(buf, std::fread(buf, 1, sizeof buf, file_));
    }
    if (file_) std::fclose(file_);
    file_ = nullptr;
    return text;
  }

 private:
  std::lock_guard<std::mutex> lock_;
  std::FILE* file_ = nullptr;
  int saved_ = -1;
};

// The first line of the decoder's words that says something is wrong with the data: libpng's warnings
// about colour profiles (iCCP, sRGB) concern metadata OpenCV does not use and are dropped.
std::string decoderComplaint(const std::string& captured) {
  std::istringstream in(captured);
  std::string line;
  while (std::getline(in, line)) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    if (line.find("iCCP") != std::string::npos || line.find("sRGB") != std::string::npos) continue;
    return line;
  }
  return "";
}

}  // namespace

std::mutex& stderrLock() {
  static std::mutex lock;
  return lock;
}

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
  if (isJpeg(b)) return jpegSize(b, width, height);
  if (isTiff(b)) return tiffSize(b, width, height);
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
  if (!imageHeaderSize(bytes, &w, &h))
    throw Error(path +
                ": not an image OpenCV can decode with its size checked first (expected PNG, PNM, BMP, TIFF "
                "or JPEG, whose headers give the size), expected the " +
                what);
  if (w == 0 || h == 0 || w * h > max_pixels)
    throw Error(path + ": the " + what + " header says " + std::to_string(w) + " x " + std::to_string(h) +
                " pixels, expected at least 1 x 1 and at most " + std::to_string(max_pixels) + " pixels");
  if (isPng(bytes) && !pngIsComplete(bytes))
    throw Error(path + ": truncated PNG (the file ends before its last chunk), expected a complete " + what +
                " file");
  if (isJpeg(bytes) && !jpegIsComplete(bytes))
    throw Error(path + ": truncated JPEG (no end-of-image marker after the scan), expected a complete " +
                what + " file");
  cv::Mat img;
  std::string complaint;
  {
    CapturedStderr captured;
    try {
      const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
      img = cv::imdecode(raw, flags);
    } catch (const cv::Exception&) {
      img.release();  // OpenCV's own pixel limit, or a decoder that throws: reported below in one line
    }
    complaint = decoderComplaint(captured.finish());
  }
  const std::string decoder_says = complaint.empty() ? "" : " (the decoder says: " + echoed(complaint) + ")";
  if (img.empty())
    throw Error(path + ": not an image OpenCV can decode (corrupt, or not PNG, PGM, TIFF, JPEG...)" +
                decoder_says + ", expected the " + what);
  // A decoder that complained and still gave pixels (a truncated JPEG comes back padded with grey): the
  // pixels are not the file's, the file is refused.
  if (!complaint.empty())
    throw Error(path + ": corrupt image data" + decoder_says + ", expected a complete " + what + " file");
  if (static_cast<std::uint64_t>(img.total()) > max_pixels)
    throw Error(path + ": " + std::to_string(img.cols) + " x " + std::to_string(img.rows) +
                " pixels, more than " + std::to_string(max_pixels) + " allowed for a " + what);
  return img;
}

}  // namespace semvs
