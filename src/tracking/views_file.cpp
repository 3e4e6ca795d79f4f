#include "semvs/tracking/views_file.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/yaml_document.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <set>

namespace semvs {
namespace {

std::string knownList(const std::set<std::string>& known) {
  std::string list;
  for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
  return list;
}

// Reads one camera entry; every message starts with "FILE: cameras[i]." and the key.
class Entry {
 public:
  Entry(const YAML::Node& node, std::string where) : node_(node), where_(std::move(where)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& expected) const {
    throw Error(where_ + key + ": expected " + expected);
  }
  bool has(const std::string& key) const { return static_cast<bool>(node_[key]); }

  double number(const std::string& key, const std::string& expected) const {
    const YAML::Node n = node_[key];
    if (!n) fail(key, expected + " (missing key)");
    return scalar(n, key, expected);
  }
  double scalar(const YAML::Node& n, const std::string& key, const std::string& expected) const {
    double v = 0;
    if (!n.IsScalar() || !YAML::convert<double>::decode(n, v) || !std::isfinite(v)) fail(key, expected);
    return v;
  }
  std::string text(const std::string& key, const std::string& expected) const {
    const YAML::Node n = node_[key];
    if (!n) fail(key, expected + " (missing key)");
    if (!n.IsScalar() || n.Scalar().empty()) fail(key, expected);
    return n.Scalar();
  }
  std::vector<double> numbers(const std::string& key, std::size_t count, const std::string& expected) const {
    const YAML::Node n = node_[key];
    if (!n) fail(key, expected + " (missing key)");
    if (!n.IsSequence() || n.size() != count) fail(key, expected);
    std::vector<double> out;
    for (const auto& item : n) out.push_back(scalar(item, key, expected));
    return out;
  }
  void checkKeys(const std::set<std::string>& known) const {
    for (const auto& kv : node_) {
      // A list or a map as a key ("? [a]: 1") has no name to compare: refused as such, not converted.
      if (!kv.first.IsScalar())
        throw Error(where_ + "?: expected a key that is a name, got a list or a map (known: " +
                    knownList(known) + ")");
      const std::string key = kv.first.Scalar();
      if (!known.count(key))
        throw Error(where_ + echoed(key) + ": unknown key (known: " + knownList(known) + ")");
    }
  }
  const YAML::Node& node() const { return node_; }
  const std::string& where() const { return where_; }

 private:
  YAML::Node node_;
  std::string where_;
};

// image_size [w, h], or 0 x 0 when the key is absent and `optional`.
void imageSize(const Entry& e, bool optional, unsigned* width, unsigned* height) {
  *width = *height = 0;
  if (optional && !e.has("image_size")) return;
  const auto size = e.numbers("image_size", 2, "[width, height], integers in [1, 8192] px");
  for (double s : size) {
    if (s < 1 || s > 8192 || s != std::floor(s))
      e.fail("image_size", "[width, height], integers in [1, 8192] px");
  }
  *width = static_cast<unsigned>(size[0]);
  *height = static_cast<unsigned>(size[1]);
}

CameraModel inlineCamera(const Entry& e) {
  CameraModel m;
  try {
    m.kind = parseCameraModelKind(e.text("model", "parallel or perspective"));
  } catch (const Error&) {
    e.fail("model", "parallel or perspective");
  }
  imageSize(e, false, &m.width, &m.height);
  const char* unit = m.kind == CameraModelKind::kParallel ? "a positive number of pixels per metre"
                                                          : "a positive number of pixels";
  m.px = e.number("px", unit);
  m.py = e.number("py", unit);
  if (!(m.px > 0)) e.fail("px", unit);
  if (!(m.py > 0)) e.fail("py", unit);
  m.u0 = e.number("u0", "a finite principal point column, pixels");
  m.v0 = e.number("v0", "a finite principal point row, pixels");
  if (e.has("distortion")) {
    const YAML::Node d = e.node()["distortion"];
    if (!d.IsMap()) e.fail("distortion", "a map of k, skew, s1, s2");
    const Entry de(d, e.where() + "distortion.");
    de.checkKeys({"k", "skew", "s1", "s2"});
    const auto term = [&](const char* key) { return de.has(key) ? de.number(key, "a finite number") : 0.0; };
    m.distortion = {term("k"), term("skew"), term("s1"), term("s2")};
  }
  return m;
}

vpHomogeneousMatrix worldFromCamera(const Entry& e) {
  const std::string expected = "[x, y, z, rx, ry, rz]: metres within 10 m and degrees within 360, finite";
  const auto p = e.numbers("world_from_camera", 6, expected);
  for (int k = 0; k < 6; ++k) {
    if (std::abs(p[k]) > (k < 3 ? 10.0 : 360.0)) e.fail("world_from_camera", expected);
  }
  return toHomogeneous(StagePose::fromArray({p[0], p[1], p[2], p[3], p[4], p[5]}));
}

std::string joinPath(const std::string& base_dir, const std::string& path) {
  if (path.empty() || path[0] == '/' || base_dir.empty()) return path;
  return base_dir + "/" + path;
}

}  // namespace

TrackingCameraModel trackingCameraModel(const CameraModel& camera) {
  if (camera.kind == CameraModelKind::kPerspective) return camera.perspective();
  return camera.parallel();
}

std::vector<TrackingCamera> ViewsFile::trackingCameras() const {
  std::vector<TrackingCamera> cams;
  for (const auto& v : views) cams.push_back({trackingCameraModel(v.camera), v.wMc.inverse()});
  return cams;
}

ViewsFile parseViewsFile(const std::string& text, const std::string& name, const std::string& base_dir,
                         const CameraFileLoader& load_camera_file) {
  YAML::Node root;
  try {
    root = loadSingleYamlDocument(text, name);
  } catch (const YAML::Exception& ex) {
    throw Error(name + ": not valid YAML (" + yamlErrorText(ex) + ")");
  }
  if (!root.IsMap()) throw Error(name + ": expected a map with the key cameras");
  const Entry top(root, name + ": ");
  top.checkKeys({"cameras"});
  const YAML::Node cameras = root["cameras"];
  if (!cameras) top.fail("cameras", "a list of cameras (missing key)");
  if (!cameras.IsSequence() || cameras.size() == 0) top.fail("cameras", "a non-empty list of cameras");

  ViewsFile out;
  std::set<std::string> names;
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    const std::string where = name + ": cameras[" + std::to_string(i) + "].";
    if (!cameras[i].IsMap())
      throw Error(where.substr(0, where.size() - 1) + ": expected a map of camera keys");
    const Entry e(cameras[i], where);
    TrackingView view;
    view.name = e.has("name") ? e.text("name", "a non-empty name") : "cam" + std::to_string(i);
    if (!names.insert(view.name).second)
      e.fail("name", "a name no other camera has ('" + view.name + "' twice)");
    if (e.has("camera_file")) {
      e.checkKeys({"name", "camera_file", "image_size", "world_from_camera"});
      if (!load_camera_file) e.fail("camera_file", "inline intrinsics (no camera-file reader here)");
      view.camera_file =
          joinPath(base_dir, e.text("camera_file", "a path to calib.yaml or a ViSP camera XML"));
      unsigned width = 0, height = 0;
      imageSize(e, true, &width, &height);
      try {
        view.camera = load_camera_file(view.camera_file, width, height);
      } catch (const Error& ex) {
        throw Error(where + "camera_file: " + ex.what());
      }
    } else {
      e.checkKeys({"name", "model", "image_size", "px", "py", "u0", "v0", "distortion", "world_from_camera"});
      view.camera = inlineCamera(e);
    }
    try {
      view.camera.validate();
    } catch (const Error& ex) {
      throw Error(where.substr(0, where.size() - 1) + ": " + ex.what());
    }
    view.wMc = worldFromCamera(e);
    out.views.push_back(std::move(view));
  }
  return out;
}

ViewsFile loadViewsFile(const std::string& path, const CameraFileLoader& load_camera_file) {
  const std::string text = readInputFile(path, kMaxTextFileBytes, "views file");
  const auto slash = path.find_last_of('/');
  const std::string base_dir = slash == std::string::npos ? "" : slash == 0 ? "/" : path.substr(0, slash);
  return parseViewsFile(text, path, base_dir, load_camera_file);
}

}  // namespace semvs
