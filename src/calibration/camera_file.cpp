#include "semvs/calibration/camera_file.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/usage_error.hpp"

#include <visp3/core/vpException.h>
#include <visp3/core/vpXmlParserCamera.h>
#include <visp3/mbt/vpMbtXmlGenericParser.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <sstream>
#include <vector>

namespace semvs {

namespace {

std::string sizeText(unsigned w, unsigned h) {
  return std::to_string(w) + "x" + std::to_string(h);
}

// ViSP's parsers report on std::cout ("Found camera with name ..."); a tool's stdout is its progress, so
// their chatter is kept out of it while they run.
class QuietStdout {
 public:
  QuietStdout() : saved_(std::cout.rdbuf(sink_.rdbuf())) {}
  ~QuietStdout() { std::cout.rdbuf(saved_); }
  QuietStdout(const QuietStdout&) = delete;
  QuietStdout& operator=(const QuietStdout&) = delete;

 private:
  std::ostringstream sink_;
  std::streambuf* saved_;
};

void validateIn(const std::string& path, const CameraModel& m) {
  try {
    m.validate();
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
}

bool isXml(const std::string& content) {
  const auto first = content.find_first_not_of(" \t\r\n");
  return first != std::string::npos && content[first] == '<';
}

// 0, stride, 2 stride, ... and n - 1: the pixels a check visits along a side of n pixels.
std::vector<unsigned> samples(unsigned n, unsigned stride) {
  std::vector<unsigned> out;
  for (unsigned i = 0; i + 1 < n; i += stride) out.push_back(i);
  out.push_back(n - 1);
  return out;
}

// Largest distance, in pixels over the image, between ViSP's kud model and the semvs model read from it.
// Their difference is a homogeneous cubic in the normalized coordinates about the principal point, so its
// largest value over the image lies on the border (a point inside is the border's, scaled down): the
// border is visited at every pixel (up to 512 per side), the inside on a coarse grid only as a guard.
// A dense grid cost about a second per file under the sanitizers.
double kudMismatchPx(const vpCameraParameters& cam, const CameraModel& m) {
  const PerspectiveProjection semvs_cam = m.perspective();
  const auto mismatch = [&](unsigned u, unsigned v) {
    const double x = (u - cam.get_u0()) / cam.get_px(), y = (v - cam.get_v0()) / cam.get_py();
    const double r2 = x * x + y * y;
    const Eigen::Vector2d visp(cam.get_u0() + cam.get_px() * x * (1 + cam.get_kud() * r2),
                               cam.get_v0() + cam.get_py() * y * (1 + cam.get_kud() * r2));
    return (semvs_cam.project({x, y, 1.0}) - visp).norm();
  };
  const unsigned longest = std::max(m.width, m.height);
  const unsigned fine = std::max(1u, longest / 512), coarse = std::max(1u, longest / 32);
  double worst = 0;
  for (const unsigned u : samples(m.width, fine))
    worst = std::max({worst, mismatch(u, 0), mismatch(u, m.height - 1)});
  for (const unsigned v : samples(m.height, fine))
    worst = std::max({worst, mismatch(0, v), mismatch(m.width - 1, v)});
  for (const unsigned v : samples(m.height, coarse))
    for (const unsigned u : samples(m.width, coarse)) worst = std::max(worst, mismatch(u, v));
  return worst;
}

// vpXmlParserCamera on `path` for one model; false if it finds no such camera.
bool parseVisp(const std::string& path, const CameraFileOptions& o,
               vpCameraParameters::vpCameraParametersProjType type, unsigned width, unsigned height,
               vpCameraParameters* cam, unsigned* file_w, unsigned* file_h) {
  const QuietStdout quiet;
  vpXmlParserCamera parser;
  try {
    if (parser.parse(*cam, path, o.camera_name, type, width, height) != vpXmlParserCamera::SEQUENCE_OK)
      return false;
  } catch (const vpException& e) {
    throw Error(path + ": not a readable ViSP camera file (" + e.getMessage() + ")");
  }
  *file_w = parser.getWidth();
  *file_h = parser.getHeight();
  return true;
}

// The image size of a camera read from a file giving (file_w, file_h), 0 x 0 if it gives none.
void setSize(const std::string& path, unsigned file_w, unsigned file_h, const CameraFileOptions& o,
             CameraModel* m) {
  if (file_w != 0 && file_h != 0) {
    m->width = file_w;
    m->height = file_h;
  } else if (o.width != 0 && o.height != 0) {
    m->width = o.width;
    m->height = o.height;
  } else {
    throw Error(path + ": the file gives no image size for the camera, and none was asked for");
  }
}

CameraModel fromVispXml(const std::string& path, const CameraFileOptions& o, bool* found) {
  vpCameraParameters cam;
  unsigned fw = 0, fh = 0;
  const bool with = o.visp_distortion && parseVisp(path, o, vpCameraParameters::perspectiveProjWithDistortion,
                                                   o.width, o.height, &cam, &fw, &fh);
  if (!with && !parseVisp(path, o, vpCameraParameters::perspectiveProjWithoutDistortion, o.width, o.height,
                          &cam, &fw, &fh)) {
    *found = false;
    return {};
  }
  *found = true;
  CameraModel m;
  m.kind = CameraModelKind::kPerspective;
  m.px = cam.get_px(), m.py = cam.get_py(), m.u0 = cam.get_u0(), m.v0 = cam.get_v0();
  setSize(path, fw, fh, o, &m);
  validateIn(path, m);
  m.distortion = PerspectiveProjection::fromVisp(cam).distortion();
  validateIn(path, m);
  if (with && cam.get_kud() != 0) {
    const double mismatch = kudMismatchPx(cam, m);
    if (!(mismatch <= kVispKudMismatchPx)) {
      std::ostringstream s;
      s << path << ": camera '" << o.camera_name << "': its kud model (px " << m.px << " != py " << m.py
        << ") differs from semvs's radial k = kud / ((px + py) / 2)^2 by up to " << mismatch << " px on the "
        << sizeText(m.width, m.height) << " image, more than " << kVispKudMismatchPx
        << " px; read its model without distortion instead";
      throw Error(s.str());
    }
  }
  return m;
}

// A ViSP tracker configuration's <camera> (px, py, u0, v0; no distortion, no size). The parser keeps what
// it was given for a key the file lacks: NaN there means "not in the file".
CameraModel fromTrackerConfig(const std::string& path, const CameraFileOptions& o, bool* found) {
  vpMbtXmlGenericParser parser(vpMbtXmlGenericParser::EDGE_PARSER);
  parser.setVerbose(false);
  vpCameraParameters unset;
  unset.initPersProjWithoutDistortion(NAN, NAN, NAN, NAN);
  parser.setCameraParameters(unset);
  vpCameraParameters cam;
  try {
    const QuietStdout quiet;
    parser.parse(path);
    parser.getCameraParameters(cam);
  } catch (const vpException&) {
    *found = false;
    return {};
  }
  *found = std::isfinite(cam.get_px()) && std::isfinite(cam.get_py()) && std::isfinite(cam.get_u0()) &&
           std::isfinite(cam.get_v0());
  if (!*found) return {};
  CameraModel m;
  m.kind = CameraModelKind::kPerspective;
  m.px = cam.get_px(), m.py = cam.get_py(), m.u0 = cam.get_u0(), m.v0 = cam.get_v0();
  setSize(path, 0, 0, o, &m);
  return m;
}

CameraModel fromXml(const std::string& path, const CameraFileOptions& o) {
  bool found = false;
  CameraModel m = fromVispXml(path, o, &found);
  if (found) return m;
  if (o.width != 0) {
    // ViSP's parser selects by size too: a camera of that name for another size is named as such.
    CameraFileOptions any = o;
    any.width = any.height = 0;
    vpCameraParameters cam;
    unsigned fw = 0, fh = 0;
    if (parseVisp(path, any, vpCameraParameters::perspectiveProjWithoutDistortion, 0, 0, &cam, &fw, &fh))
      throw Error(path + ": camera '" + o.camera_name + "' is for " + sizeText(fw, fh) + " images, not " +
                  sizeText(o.width, o.height));
  }
  m = fromTrackerConfig(path, o, &found);
  if (found) return m;
  throw Error(path + ": expected a ViSP camera file with a camera named '" + o.camera_name +
              (o.width ? "' for " + sizeText(o.width, o.height) + " images" : "'") +
              " (vpXmlParserCamera), or a ViSP tracker configuration with <camera> px, py, u0, v0");
}

}  // namespace

void CameraFileOptions::validate() const {
  if ((width == 0) != (height == 0))
    throw Error("camera file options: width and height are both 0 (the file's) or both given, got " +
                sizeText(width, height));
}

CameraModel cameraModelFrom(const CalibrationFile& f) {
  CameraModel m;
  m.kind = f.model;
  m.px = f.px, m.py = f.py, m.u0 = f.u0, m.v0 = f.v0;
  m.distortion = f.distortion;
  m.width = f.width, m.height = f.height;
  return m;
}

CameraModel loadCameraModel(const std::string& path, const CameraFileOptions& options) {
  options.validate();
  const std::string content = readInputFile(path, kMaxTextFileBytes, "camera");
  CameraModel m;
  if (isXml(content)) {
    m = fromXml(path, options);
  } else {
    m = cameraModelFrom(loadCalibrationYaml(path));
    if (options.width != 0 && (m.width != options.width || m.height != options.height))
      throw Error(path + ": key image_size is " + sizeText(m.width, m.height) + ", expected " +
                  sizeText(options.width, options.height));
  }
  validateIn(path, m);
  return m;
}

CameraModel loadParallelCamera(const std::string& path, const std::string& needed_by,
                               const CameraFileOptions& options) {
  CameraModel m = loadCameraModel(path, options);
  if (m.kind != CameraModelKind::kParallel)
    throw UsageError(path + ": a perspective camera; " + needed_by +
                     " needs the parallel model (an SEM at about 500x and above)");
  return m;
}

}  // namespace semvs
