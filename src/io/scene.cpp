#include "semvs/io/scene.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/atomic_file.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <set>
#include <sstream>

namespace semvs {
namespace fs = std::filesystem;

const char* toString(ProjectionKind kind) {
  return kind == ProjectionKind::kParallel ? "parallel" : "perspective";
}

namespace {

// Reads one scene file and says, in one line, which key was wrong and what was expected.
class SceneReader {
 public:
  explicit SceneReader(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& expected, const YAML::Node& got) const {
    std::string shown;
    if (!got.IsDefined() || got.IsNull())
      shown = "nothing";
    else if (got.IsScalar())
      shown = "'" + got.Scalar() + "'";
    else
      shown = got.IsSequence() ? "a list" : "a map";
    throw Error(file_ + ": key '" + key + "': expected " + expected + ", got " + shown);
  }

  YAML::Node section(const YAML::Node& root, const std::string& name, bool required,
                     const std::set<std::string>& allowed) const {
    const YAML::Node n = root[name];
    if (!n.IsDefined() || n.IsNull()) {
      if (required) throw Error(file_ + ": missing section '" + name + "'");
      return YAML::Node();
    }
    if (!n.IsMap()) fail(name, "a map of keys", n);
    for (const auto& kv : n) {
      if (!kv.first.IsScalar())
        throw Error(file_ + ": a key of section '" + name + "' is not a plain name (a list, a map or null)");
      const std::string key = kv.first.Scalar();
      if (!allowed.count(key)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        throw Error(file_ + ": unknown key '" + name + "." + key + "' (known: " + list + ")");
      }
    }
    return n;
  }

  double number(const YAML::Node& sec, const std::string& sec_name, const std::string& key, double def,
                bool positive = false, bool non_negative = false) const {
    const YAML::Node n = sec.IsDefined() ? sec[key] : YAML::Node();
    if (!n.IsDefined() || n.IsNull()) return def;
    const std::string full = sec_name + "." + key;
    const std::string expected = positive       ? "a positive number"
                                 : non_negative ? "a non-negative number"
                                                : "a number";
    if (!n.IsScalar()) fail(full, expected, n);
    double v;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      fail(full, expected, n);
    }
    if (!std::isfinite(v) || (positive && !(v > 0)) || (non_negative && v < 0)) fail(full, expected, n);
    return v;
  }

  long integer(const YAML::Node& sec, const std::string& sec_name, const std::string& key, long def, long lo,
               long hi) const {
    const YAML::Node n = sec.IsDefined() ? sec[key] : YAML::Node();
    if (!n.IsDefined() || n.IsNull()) return def;
    const std::string full = sec_name + "." + key;
    const std::string expected = "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
    if (!n.IsScalar()) fail(full, expected, n);
    long v;
    try {
      v = n.as<long>();
    } catch (const YAML::Exception&) {
      fail(full, expected, n);
    }
    if (v < lo || v > hi) fail(full, expected, n);
    return v;
  }

  std::vector<double> list(const YAML::Node& sec, const std::string& sec_name, const std::string& key,
                           size_t size, const std::string& expected) const {
    const YAML::Node n = sec[key];
    const std::string full = sec_name + "." + key;
    if (!n.IsSequence() || n.size() != size) fail(full, expected, n);
    std::vector<double> out;
    for (const auto& e : n) {
      try {
        out.push_back(e.as<double>());
      } catch (const YAML::Exception&) {
        fail(full, expected, n);
      }
      if (!std::isfinite(out.back())) fail(full, expected, n);
    }
    return out;
  }

  StagePose pose(const YAML::Node& sec, const std::string& key) const {
    if (!sec.IsDefined() || !sec[key].IsDefined() || sec[key].IsNull()) return StagePose();
    const auto v = list(sec, "stage", key, 6, "6 numbers [x, y, z (m), rx, ry, rz (deg)]");
    return StagePose::fromArray({v[0], v[1], v[2], v[3], v[4], v[5]});
  }

 private:
  std::string file_;
};

}  // namespace

Scene loadScene(const std::string& path) {
  if (!fs::exists(path)) throw Error(path + ": scene file not found");
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    throw Error(path + ": not valid YAML (line " + std::to_string(e.mark.line + 1) + ": " + e.msg + ")");
  }
  if (!root.IsMap()) throw Error(path + ": expected a map with sections sem, sample, stage");
  for (const auto& kv : root) {
    if (!kv.first.IsScalar())
      throw Error(path + ": a section name is not a plain name (a list, a map or null)");
    const std::string k = kv.first.Scalar();
    if (k != "sem" && k != "sample" && k != "stage")
      throw Error(path + ": unknown section '" + k + "' (known: sem, sample, stage)");
  }
  const SceneReader r(path);
  Scene scene;
  scene.path = path;
  SemSettings& s = scene.sem;
  const YAML::Node sem = r.section(
      root, "sem", true,
      {"image_size", "magnification", "px_per_m_per_mag", "px", "py", "working_distance", "aperture",
       "screen_pixel", "scan_speed", "projection", "seed", "probe_size", "perspective_distance",
       "drift_speed", "noise_scale", "brightness_per_wd", "contrast_per_wd", "scan_bands"});
  if (sem["image_size"].IsDefined()) {
    const auto v = r.list(sem, "sem", "image_size", 2, "[width, height] in pixels, each in [16, 16384]");
    if (v[0] != std::floor(v[0]) || v[1] != std::floor(v[1]) || v[0] < 16 || v[1] < 16 || v[0] > 16384 ||
        v[1] > 16384)
      r.fail("sem.image_size", "[width, height] in pixels, each in [16, 16384]", sem["image_size"]);
    s.width = static_cast<unsigned>(v[0]);
    s.height = static_cast<unsigned>(v[1]);
  }
  s.magnification = r.number(sem, "sem", "magnification", s.magnification, true);
  s.px_per_m_per_mag = r.number(sem, "sem", "px_per_m_per_mag", s.px_per_m_per_mag, true);
  s.px = r.number(sem, "sem", "px", 0, true);
  s.py = r.number(sem, "sem", "py", 0, true);
  if ((s.px > 0) != (s.py > 0))
    throw Error(path + ": keys 'sem.px' and 'sem.py' go together: give both or neither");
  s.working_distance = r.number(sem, "sem", "working_distance", s.working_distance, true);
  s.aperture = r.number(sem, "sem", "aperture", s.aperture, true);
  s.screen_pixel = r.number(sem, "sem", "screen_pixel", s.screen_pixel, true);
  s.scan_speed = static_cast<int>(r.integer(sem, "sem", "scan_speed", s.scan_speed, 1, 8));
  if (sem["projection"].IsDefined()) {
    const YAML::Node n = sem["projection"];
    const std::string p = n.IsScalar() ? n.Scalar() : "";
    if (p == "parallel")
      s.projection = ProjectionKind::kParallel;
    else if (p == "perspective")
      s.projection = ProjectionKind::kPerspective;
    else
      r.fail("sem.projection", "parallel or perspective", n);
  }
  s.seed =
      static_cast<uint64_t>(r.integer(sem, "sem", "seed", static_cast<long>(s.seed), 0, 0x7fffffffffffffffL));
  s.probe_size = r.number(sem, "sem", "probe_size", s.probe_size, false, true);
  s.perspective_distance = r.number(sem, "sem", "perspective_distance", s.perspective_distance, true);
  s.drift_speed = r.number(sem, "sem", "drift_speed", s.drift_speed, false, true);
  s.noise_scale = r.number(sem, "sem", "noise_scale", s.noise_scale, false, true);
  s.brightness_per_wd = r.number(sem, "sem", "brightness_per_wd", s.brightness_per_wd);
  s.contrast_per_wd = r.number(sem, "sem", "contrast_per_wd", s.contrast_per_wd);
  s.scan_bands = static_cast<int>(r.integer(sem, "sem", "scan_bands", s.scan_bands, 1, 4096));

  const YAML::Node sample = r.section(root, "sample", true, {"texture", "texture_pixel_size"});
  const YAML::Node tex = sample["texture"];
  if (!tex.IsDefined() || !tex.IsScalar() || tex.Scalar().empty())
    r.fail("sample.texture", "the path of a grayscale image", tex);
  fs::path texture(tex.Scalar());
  if (texture.is_relative()) texture = fs::absolute(path).parent_path() / texture;
  scene.sample.texture = texture.lexically_normal().string();
  if (!fs::is_regular_file(scene.sample.texture))
    throw Error(path + ": key 'sample.texture': file '" + scene.sample.texture + "' not found");
  scene.sample.texture_pixel_size =
      r.number(sample, "sample", "texture_pixel_size", scene.sample.texture_pixel_size, true);

  const YAML::Node stage = r.section(root, "stage", false, {"initial_pose", "desired_pose"});
  scene.stage.initial_pose = r.pose(stage, "initial_pose");
  scene.stage.desired_pose = r.pose(stage, "desired_pose");
  return scene;
}

void saveScene(const Scene& scene, const std::string& path) {
  const SemSettings& s = scene.sem;
  YAML::Emitter e;
  e.SetDoublePrecision(10);
  e << YAML::BeginMap;
  e << YAML::Key << "sem" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "image_size" << YAML::Value << YAML::Flow << YAML::BeginSeq << s.width << s.height
    << YAML::EndSeq;
  e << YAML::Key << "magnification" << YAML::Value << s.magnification;
  e << YAML::Key << "px_per_m_per_mag" << YAML::Value << s.px_per_m_per_mag;
  if (s.px > 0) e << YAML::Key << "px" << YAML::Value << s.px << YAML::Key << "py" << YAML::Value << s.py;
  e << YAML::Key << "working_distance" << YAML::Value << s.working_distance;
  e << YAML::Key << "aperture" << YAML::Value << s.aperture;
  e << YAML::Key << "screen_pixel" << YAML::Value << s.screen_pixel;
  e << YAML::Key << "scan_speed" << YAML::Value << s.scan_speed;
  e << YAML::Key << "projection" << YAML::Value << toString(s.projection);
  e << YAML::Key << "seed" << YAML::Value << s.seed;
  e << YAML::Key << "probe_size" << YAML::Value << s.probe_size;
  e << YAML::Key << "perspective_distance" << YAML::Value << s.perspective_distance;
  e << YAML::Key << "drift_speed" << YAML::Value << s.drift_speed;
  e << YAML::Key << "noise_scale" << YAML::Value << s.noise_scale;
  e << YAML::Key << "brightness_per_wd" << YAML::Value << s.brightness_per_wd;
  e << YAML::Key << "contrast_per_wd" << YAML::Value << s.contrast_per_wd;
  e << YAML::Key << "scan_bands" << YAML::Value << s.scan_bands;
  e << YAML::EndMap;
  e << YAML::Key << "sample" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "texture" << YAML::Value << scene.sample.texture;
  e << YAML::Key << "texture_pixel_size" << YAML::Value << scene.sample.texture_pixel_size;
  e << YAML::EndMap;
  auto pose = [&](const char* key, const StagePose& p) {
    e << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (double v : p.toArray()) e << v;
    e << YAML::EndSeq;
  };
  e << YAML::Key << "stage" << YAML::Value << YAML::BeginMap;
  pose("initial_pose", scene.stage.initial_pose);
  pose("desired_pose", scene.stage.desired_pose);
  e << YAML::EndMap << YAML::EndMap;
  writeFileAtomically(path, std::string(e.c_str()) + "\n");
}

}  // namespace semvs
