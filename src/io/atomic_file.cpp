#include "semvs/io/atomic_file.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgcodecs.hpp>

#include <unistd.h>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

namespace semvs {
namespace fs = std::filesystem;
namespace {

// A sibling path, so that the final rename stays on one file system (and is atomic there).
std::string temporarySibling(const std::string& path) {
  static thread_local std::mt19937_64 rng(std::random_device{}() ^ static_cast<uint64_t>(::getpid()));
  const fs::path p(path);
  char suffix[32];
  std::snprintf(suffix, sizeof suffix, ".tmp%016llx", static_cast<unsigned long long>(rng()));
  return (p.parent_path() / ("." + p.filename().string() + suffix)).string();
}

void renameInto(const std::string& tmp, const std::string& path) {
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp);
    throw Error(path + ": cannot write (rename failed: " + ec.message() + ")");
  }
}

}  // namespace

void ensureDirectory(const std::string& path) {
  if (path.empty()) return;
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec || !fs::is_directory(path)) throw Error(path + ": cannot create directory (" + ec.message() + ")");
}

void writeFileAtomically(const std::string& path, const std::string& content) {
  const std::string tmp = temporarySibling(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error(path + ": cannot write (" + std::strerror(errno) + ")");
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
    out.flush();
    if (!out) {
      out.close();
      fs::remove(tmp);
      throw Error(path + ": write failed (" + std::strerror(errno) + ")");
    }
  }
  renameInto(tmp, path);
}

void writeImageAtomically(const std::string& path, const cv::Mat& image) {
  const std::string ext = fs::path(path).extension().string();
  if (ext.empty()) throw Error(path + ": an image file name needs an extension (.png, .pgm, .tif)");
  std::vector<uchar> buf;
  try {
    if (!cv::imencode(ext, image, buf)) throw Error(path + ": cannot encode image as " + ext);
  } catch (const cv::Exception& e) {
    throw Error(path + ": cannot encode image as " + ext + " (" + e.msg + ")");
  }
  writeFileAtomically(path, std::string(buf.begin(), buf.end()));
}

}  // namespace semvs
