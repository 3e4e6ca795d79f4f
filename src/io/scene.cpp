#include "semvs/io/scene.hpp"
#include "semvs/io/yaml_document.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/atomic_file.hpp"
#include "semvs/io/input_file.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>
#include <sstream>

namespace semvs {
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kFwhmToSigma = 1.0 / 2.3548200450309493;  // as the renderer: the beam diameter is a FWHM

std::string show(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

// "[1024, 768]" for a list of scalars, else "a list"; a long list is cut as echoed() cuts a value.
std::string flowList(const YAML::Node& n) {
  std::string out = "[";
  for (const auto& e : n) {
    if (!e.IsScalar()) return "a list";
    out += (out.size() > 1 ? ", " : "") + echoed(e.Scalar());
    if (out.size() > kMaxEchoedChars) return echoed(out) + "]";
  }
  return out + "]";
}

// Reads one scene file and says, in one line, which key was wrong and what was expected.
class SceneReader {
 public:
  explicit SceneReader(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& expected, const YAML::Node& got) const {
    std::string shown;
    if (!got.IsDefined())
      shown = "nothing (the key is missing)";
    else if (got.IsNull())
      shown = "an empty value";
    else if (got.IsScalar())
      shown = "'" + echoed(got.Scalar()) + "'";
    else if (got.IsSequence())
      shown = flowList(got);
    else
      shown = "a map";
    throw Error(file_ + ": key '" + key + "': expected " + expected + ", got " + shown);
  }
  [[noreturn]] void fail(const std::string& key, const std::string& message) const {
    throw Error(file_ + ": key '" + key + "': " + message);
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
        throw Error(file_ + ": unknown key '" + name + "." + echoed(key) + "' (known: " + list + ")");
      }
    }
    return n;
  }

  // A number in [lo, hi]. A key written with an empty value is refused, never read as its default; a
  // missing key is refused when required, else gives `def`.
  double number(const YAML::Node& sec, const std::string& sec_name, const std::string& key, double def,
                double lo, double hi, bool required, const std::string& unit = "") const {
    const YAML::Node n = sec.IsDefined() ? sec[key] : YAML::Node();
    const std::string full = sec_name + "." + key;
    const std::string expected = "a number in [" + show(lo) + ", " + show(hi) + "]" + unit;
    if (!n.IsDefined()) {
      if (required) fail(full, expected, n);
      return def;
    }
    if (!n.IsScalar()) fail(full, expected, n);
    double v;
    if (!YAML::convert<double>::decode(n, v) || !std::isfinite(v) || !(v >= lo && v <= hi))
      fail(full, expected, n);
    return v;
  }

  long integer(const YAML::Node& sec, const std::string& sec_name, const std::string& key, long def, long lo,
               long hi, bool required) const {
    const YAML::Node n = sec.IsDefined() ? sec[key] : YAML::Node();
    const std::string full = sec_name + "." + key;
    const std::string expected = "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
    if (!n.IsDefined()) {
      if (required) fail(full, expected, n);
      return def;
    }
    if (!n.IsScalar()) fail(full, expected, n);
    long v;
    if (!YAML::convert<long>::decode(n, v) || v < lo || v > hi) fail(full, expected, n);
    return v;
  }

  std::vector<double> list(const YAML::Node& sec, const std::string& sec_name, const std::string& key,
                           size_t size, const std::string& expected, double lo, double hi) const {
    const YAML::Node n = sec[key];
    const std::string full = sec_name + "." + key;
    if (!n.IsDefined() || !n.IsSequence() || n.size() != size) fail(full, expected, n);
    std::vector<double> out;
    for (const auto& e : n) {
      double v;
      if (!e.IsScalar() || !YAML::convert<double>::decode(e, v) || !std::isfinite(v) || !(v >= lo && v <= hi))
        fail(full, expected, n);
      out.push_back(v);
    }
    return out;
  }

  // A stage pose; the stage's own travel is checked by the tools that move it (it is the stage's setting).
  StagePose pose(const YAML::Node& sec, const std::string& key) const {
    if (!sec.IsDefined() || !sec[key].IsDefined()) return StagePose();
    const auto v = list(sec, "stage", key, 6,
                        "6 numbers [x, y, z (m, within +-1), rx, ry, rz (deg, within +-360)]", -360, 360);
    for (int i = 0; i < 3; ++i)
      if (std::abs(v[i]) > 1)
        fail("stage." + key, "6 numbers [x, y, z (m, within +-1), rx, ry, rz (deg)]", sec[key]);
    return StagePose::fromArray({v[0], v[1], v[2], v[3], v[4], v[5]});
  }

 private:
  std::string file_;
};

// stage.sem_from_stage_base within kSceneMaxCmfOffset, kSceneMaxCmfDepthOffset and kSceneMaxCmfRotationDeg
// of the default cMf (a rotation of 180 deg about x, origin on the axis at the working distance).
StagePose checkSemFromStageBase(const StagePose& p, double working_distance, const SceneReader& r) {
  const std::string expected = "[x, y, z, rx, ry, rz] within " + show(kSceneMaxCmfOffset) + " m in x, y, " +
                               show(kSceneMaxCmfDepthOffset) + " m of the working distance in z and " +
                               show(kSceneMaxCmfRotationDeg) +
                               " deg of the default rotation (rx 180 deg), got " + p.toString();
  const Eigen::Matrix3d R = rotationFromXyzFixed(deg2rad(p.rx_deg), deg2rad(p.ry_deg), deg2rad(p.rz_deg));
  const Eigen::Matrix3d R0 = rotationFromXyzFixed(kPi, 0, 0);
  const double angle = rad2deg(Eigen::AngleAxisd(R0.transpose() * R).angle());
  if (std::abs(p.x) > kSceneMaxCmfOffset || std::abs(p.y) > kSceneMaxCmfOffset ||
      std::abs(p.z - working_distance) > kSceneMaxCmfDepthOffset || angle > kSceneMaxCmfRotationDeg)
    r.fail("stage.sem_from_stage_base", expected);
  return p;
}

// Bounds that tie the SEM settings to what the renderer can do in bounded time and memory
// (docs/scene-file.md gives the reasons).
void checkSceneBudget(const Scene& scene, const SceneReader& r, const YAML::Node& sem) {
  const SemSettings& s = scene.sem;
  const double px = s.pxPerMetre(), py = s.pyPerMetre();
  for (const double v : {px, py})
    if (!(v >= kSceneMinPixelsPerMetre && v <= kSceneMaxPixelsPerMetre))
      r.fail(s.px > 0 ? "sem.px" : "sem.px_per_m_per_mag",
             "pixels per metre on the sample (px_per_m_per_mag x magnification, or px, py) must be in [" +
                 show(kSceneMinPixelsPerMetre) + ", " + show(kSceneMaxPixelsPerMetre) + "], got " + show(v));
  if (px / py > 10 || py / px > 10)
    r.fail("sem.py", "px / py must be within [0.1, 10], got " + show(px / py));
  const double alpha = s.aperture / (2 * s.working_distance);
  if (alpha > kSceneMaxBeamHalfAngle)
    r.fail("sem.aperture", "the beam half-angle aperture / (2 working_distance) must be at most " +
                               show(kSceneMaxBeamHalfAngle) + " rad, got " + show(alpha) + " (aperture " +
                               show(s.aperture) + " m)");
  // The blur the scene's own frames need: the poses' depth, the depth span of a tilted sample over the
  // field, and the 10 DOF the autofocus and the sweeps explore around focus.
  const double half_diagonal = 0.5 * std::hypot(s.width / px, s.height / py);
  double dz = 0;
  for (const StagePose& p : {scene.stage.initial_pose, scene.stage.desired_pose}) {
    const double tilt = std::min(0.5 * kPi, std::hypot(p.rx_deg, p.ry_deg) * kPi / 180);
    dz = std::max(dz, std::abs(p.z) + half_diagonal * std::sin(tilt));
  }
  if (scene.stage.sem_from_stage_base)
    dz += std::abs(scene.stage.sem_from_stage_base->z - s.working_distance);
  dz += kSceneBlurDepthOfFields * s.depthOfField();
  const double d0 = s.probe_size > 0 ? s.probe_size : 0.5 / std::sqrt(px * py);
  const double beam = 2 * alpha * dz;
  const double sigma = std::sqrt(d0 * d0 + beam * beam) * kFwhmToSigma * std::sqrt(px * py);
  if (sigma > kSceneMaxBlurSigmaPixels) {
    const bool probe = d0 * kFwhmToSigma * std::sqrt(px * py) > kSceneMaxBlurSigmaPixels;
    r.fail(probe ? "sem.probe_size" : "sem.aperture",
           "the beam blur would reach sigma = " + show(sigma) + " pixels at " + show(dz) +
               " m from focus (the stage poses' depth and tilt plus " + show(kSceneBlurDepthOfFields) +
               " DOF), more than the renderer's budget of " + show(kSceneMaxBlurSigmaPixels) +
               " pixels; use a smaller aperture or probe_size, or a lower magnification");
  }
  const double drift_px = s.drift_speed * std::max(px, py);
  if (drift_px > kSceneMaxDriftPixelsPerSecond)
    r.fail("sem.drift_speed",
           "expected at most " + show(kSceneMaxDriftPixelsPerSecond) + " pixel per second (" +
               show(kSceneMaxDriftPixelsPerSecond / std::max(px, py)) + " m/s here), got " +
               show(s.drift_speed) + " m/s (" + show(drift_px) + " pixels per second)");
  if (s.scan_bands > static_cast<int>(s.height))
    r.fail("sem.scan_bands", "at most the image height (" + std::to_string(s.height) + ")",
           sem["scan_bands"]);
}

Scene parseScene(const YAML::Node& root, const std::string& path) {
  if (!root.IsMap()) throw Error(path + ": expected a map with sections sem, sample, stage");
  for (const auto& kv : root) {
    if (!kv.first.IsScalar())
      throw Error(path + ": a section name is not a plain name (a list, a map or null)");
    const std::string k = kv.first.Scalar();
    if (k != "sem" && k != "sample" && k != "stage")
      throw Error(path + ": unknown section '" + echoed(k) + "' (known: sem, sample, stage)");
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
  const std::string size_expected = "[width, height] in pixels, each an integer in [" +
                                    std::to_string(kSceneMinImageSide) + ", " +
                                    std::to_string(kSceneMaxImageSide) + "], width x height at most " +
                                    std::to_string(static_cast<long>(kSceneMaxImagePixels));
  const auto v = r.list(sem, "sem", "image_size", 2, size_expected, kSceneMinImageSide, kSceneMaxImageSide);
  if (v[0] != std::floor(v[0]) || v[1] != std::floor(v[1]) || v[0] * v[1] > kSceneMaxImagePixels)
    r.fail("sem.image_size", size_expected, sem["image_size"]);
  s.width = static_cast<unsigned>(v[0]);
  s.height = static_cast<unsigned>(v[1]);
  s.magnification = r.number(sem, "sem", "magnification", 0, 10, 500000, true);
  s.px = r.number(sem, "sem", "px", 0, kSceneMinPixelsPerMetre, kSceneMaxPixelsPerMetre, false,
                  " pixels per metre");
  s.py = r.number(sem, "sem", "py", 0, kSceneMinPixelsPerMetre, kSceneMaxPixelsPerMetre, false,
                  " pixels per metre");
  if ((s.px > 0) != (s.py > 0))
    throw Error(path + ": keys 'sem.px' and 'sem.py' go together: give both or neither");
  // px_per_m_per_mag is required unless px and py are given.
  s.px_per_m_per_mag = r.number(sem, "sem", "px_per_m_per_mag", s.px_per_m_per_mag, 1e2, 1e6, s.px == 0,
                                " pixels per metre at 1x");
  s.working_distance = r.number(sem, "sem", "working_distance", 0, 1e-3, 50e-3, true, " m");
  s.aperture = r.number(sem, "sem", "aperture", 0, 1e-6, 1e-3, true, " m");
  s.screen_pixel = r.number(sem, "sem", "screen_pixel", 0, 1e-6, 1e-2, true, " m");
  s.scan_speed = static_cast<int>(r.integer(sem, "sem", "scan_speed", 0, 1, 8, true));
  const YAML::Node proj = sem["projection"];
  const std::string p = proj.IsDefined() && proj.IsScalar() ? proj.Scalar() : "";
  if (p == "parallel")
    s.projection = CameraModelKind::kParallel;
  else if (p == "perspective")
    s.projection = CameraModelKind::kPerspective;
  else
    r.fail("sem.projection", "parallel or perspective", proj);
  s.seed = static_cast<uint64_t>(r.integer(sem, "sem", "seed", 0, 0, 0x7fffffffffffffffL, true));
  s.probe_size = r.number(sem, "sem", "probe_size", s.probe_size, 0, 1e-5, false, " m (0: half a pixel)");
  s.perspective_distance =
      r.number(sem, "sem", "perspective_distance", s.perspective_distance, 1e-3, 1, false, " m");
  s.drift_speed = r.number(sem, "sem", "drift_speed", s.drift_speed, 0, 1e-3, false, " m/s");
  s.noise_scale = r.number(sem, "sem", "noise_scale", s.noise_scale, 0, 10, false);
  s.brightness_per_wd =
      r.number(sem, "sem", "brightness_per_wd", s.brightness_per_wd, -20, 20, false, " per m");
  s.contrast_per_wd = r.number(sem, "sem", "contrast_per_wd", s.contrast_per_wd, -20, 20, false, " per m");
  s.scan_bands = static_cast<int>(r.integer(sem, "sem", "scan_bands", s.scan_bands, 1, 4096, false));

  const YAML::Node sample = r.section(root, "sample", true, {"texture", "texture_pixel_size"});
  const YAML::Node tex = sample["texture"];
  if (!tex.IsDefined() || !tex.IsScalar() || tex.Scalar().empty())
    r.fail("sample.texture", "the path of a grayscale image", tex);
  // PATH_MAX: a longer value names no file, and the message below would echo it whole.
  if (tex.Scalar().size() > 4096)
    r.fail("sample.texture", "the path of a grayscale image (at most 4096 characters)", tex);
  fs::path texture(tex.Scalar());
  if (texture.is_relative()) texture = fs::absolute(path).parent_path() / texture;
  scene.sample.texture = texture.lexically_normal().string();
  try {
    checkInputFile(scene.sample.texture, kMaxImageFileBytes, "texture");
  } catch (const Error& e) {
    throw Error(path + ": key 'sample.texture': file " + e.what());
  }
  scene.sample.texture_pixel_size =
      r.number(sample, "sample", "texture_pixel_size", 0, 1e-11, 1e-3, true, " m");

  const YAML::Node stage =
      r.section(root, "stage", false, {"initial_pose", "desired_pose", "sem_from_stage_base"});
  scene.stage.initial_pose = r.pose(stage, "initial_pose");
  scene.stage.desired_pose = r.pose(stage, "desired_pose");
  if (stage.IsDefined() && stage["sem_from_stage_base"].IsDefined())
    scene.stage.sem_from_stage_base =
        checkSemFromStageBase(r.pose(stage, "sem_from_stage_base"), scene.sem.working_distance, r);
  checkSceneBudget(scene, r, sem);
  return scene;
}

}  // namespace

Scene loadScene(const std::string& path) {
  const std::string text = readInputFile(path, kMaxTextFileBytes, "scene");
  try {
    return parseScene(loadSingleYamlDocument(text, path), path);
  } catch (const YAML::Exception& e) {
    // yaml-cpp's own words name neither the file nor the key: say where in the file.
    throw Error(path + ": not valid YAML (" + yamlErrorText(e) + ")");
  }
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
  if (scene.stage.sem_from_stage_base) pose("sem_from_stage_base", *scene.stage.sem_from_stage_base);
  e << YAML::EndMap << YAML::EndMap;
  writeFileAtomically(path, std::string(e.c_str()) + "\n");
}

}  // namespace semvs
