#include "semvs/io/atomic_file.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/output_set.hpp"

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

namespace semvs {
namespace fs = std::filesystem;

void ensureDirectory(const std::string& path) {
  if (path.empty()) return;
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec || !fs::is_directory(path)) throw Error(path + ": cannot create directory (" + ec.message() + ")");
}

// A set of one output: the same checks (a regular file or nothing, its directory exists) and the same
// temporary-then-rename as the tools' outputs.
void writeFileAtomically(const std::string& path, const std::string& content) {
  OutputSet out;
  out.addOutput(path, "");
  out.stage(path, content);
  out.commit();
}

std::string encodeImage(const std::string& path, const cv::Mat& image) {
  const std::string ext = fs::path(path).extension().string();
  if (ext.empty()) throw Error(path + ": an image file name needs an extension (.png, .pgm, .tif)");
  std::vector<uchar> buf;
  try {
    if (!cv::imencode(ext, image, buf)) throw Error(path + ": cannot encode image as " + ext);
  } catch (const cv::Exception& e) {
    throw Error(path + ": cannot encode image as " + ext + " (" + e.msg + ")");
  }
  return std::string(buf.begin(), buf.end());
}

void writeImageAtomically(const std::string& path, const cv::Mat& image) {
  writeFileAtomically(path, encodeImage(path, image));
}

}  // namespace semvs
