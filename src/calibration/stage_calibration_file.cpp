#include "semvs/calibration/stage_calibration_file.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/atomic_file.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/yaml_document.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <set>
#include <sstream>

namespace semvs {

namespace {

const char* const kPoseNames[6] = {"x", "y", "z", "rx", "ry", "rz"};

// Reads a file's YAML map and refuses keys outside `known`.
YAML::Node loadMap(const std::string& path, const std::string& what, const std::set<std::string>& known) {
  const std::string content = readInputFile(path, kMaxTextFileBytes, what);
  YAML::Node root;
  try {
    root = loadSingleYamlDocument(content, path);
  } catch (const YAML::Exception& ex) {
    throw Error(path + ": not valid YAML (" + yamlErrorText(ex) + ")");
  }
  if (!root.IsMap()) throw Error(path + ": expected a map of " + what + " keys");
  for (const auto& kv : root) {
    if (!kv.first.IsScalar()) throw Error(path + ": a key is not a plain name (a list, a map or null)");
    if (!known.count(kv.first.Scalar())) throw Error(path + ": unknown key " + echoed(kv.first.Scalar()));
  }
  return root;
}

std::string range(double lo, double hi) {
  std::ostringstream s;
  s << "[" << lo << ", " << hi << "]";
  return s.str();
}

// A finite number in [lo, hi] (or (lo, hi] with open_lo), named by its key in the message.
double number(const std::string& path, const YAML::Node& n, const std::string& key, double lo, double hi,
              bool open_lo = false) {
  if (!n) throw Error(path + ": missing key " + key);
  double v;
  if (n.IsNull() || !n.IsScalar() || !YAML::convert<double>::decode(n, v))
    throw Error(path + ": key " + key + " is not a number");
  if (!std::isfinite(v)) throw Error(path + ": key " + key + " is not finite");
  if (v < lo || v > hi || (open_lo && v == lo))
    throw Error(path + ": key " + key + " is " + std::to_string(v) + ", expected a value in " +
                (open_lo ? "(" + range(lo, hi).substr(1) : range(lo, hi)));
  return v;
}

std::array<double, 6> six(const std::string& path, const YAML::Node& root, const std::string& key,
                          const std::array<double, 6>& lo, const std::array<double, 6>& hi,
                          const std::array<bool, 6>& open_lo) {
  const YAML::Node n = root[key];
  if (!n) throw Error(path + ": missing key " + key);
  if (!n.IsSequence() || n.size() != 6)
    throw Error(path + ": key " + key + " must be [x, y, z, rx, ry, rz] (metres, degrees)");
  std::array<double, 6> out;
  for (int i = 0; i < 6; ++i)
    out[i] = number(path, n[i], key + "[" + kPoseNames[i] + "]", lo[i], hi[i], open_lo[i]);
  return out;
}

void emitSix(YAML::Emitter& e, const std::string& key, const std::array<double, 6>& a) {
  e << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (double v : a) e << v;
  e << YAML::EndSeq;
}

std::string finish(YAML::Emitter& e, const std::string& what) {
  if (!e.good()) throw Error("cannot format the " + what + " (" + e.GetLastError() + ")");
  return std::string(e.c_str()) + "\n";
}

}  // namespace

std::string stageCalibrationYaml(const StageCalibrationFile& f) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  e << YAML::Comment("semvs-calibrate-stage output; docs/stage-calibration.md");
  e << YAML::BeginMap;
  emitSix(e, "sem_from_stage_base", f.sem_from_stage_base.toArray());
  emitSix(e, "sem_from_stage_base_std", f.sem_from_stage_base_std);
  e << YAML::Key << "units" << YAML::Value << "metres, degrees; R = Rz Ry Rx";
  e << YAML::Key << "views" << YAML::Value << f.views;
  e << YAML::Key << "rms_px" << YAML::Value << f.rms_px;
  e << YAML::Key << "depth_source" << YAML::Value << f.depth_source;
  e << YAML::EndMap;
  return finish(e, "stage calibration");
}

void saveStageCalibration(const StageCalibrationFile& f, const std::string& path) {
  writeFileAtomically(path, stageCalibrationYaml(f));
}

StageCalibrationFile loadStageCalibration(const std::string& path) {
  const YAML::Node root =
      loadMap(path, "stage calibration",
              {"sem_from_stage_base", "sem_from_stage_base_std", "units", "views", "rms_px", "depth_source"});
  const double t = kStageCalibrationMaxTranslation, ts = kStageCalibrationMaxTranslationStd,
               as = kStageCalibrationMaxAngleStd;
  StageCalibrationFile f;
  f.sem_from_stage_base =
      StagePose::fromArray(six(path, root, "sem_from_stage_base", {-t, -t, 0, -180, -90, -180},
                               {t, t, t, 180, 90, 180}, {false, false, true, false, false, false}));
  f.sem_from_stage_base_std = six(path, root, "sem_from_stage_base_std", {0, 0, 0, 0, 0, 0},
                                  {ts, ts, ts, as, as, as}, {false, false, false, false, false, false});
  f.views = static_cast<int>(number(path, root["views"], "views", 1, 100000));
  if (root["views"].as<double>() != f.views) throw Error(path + ": key views must be a whole number");
  f.rms_px = number(path, root["rms_px"], "rms_px", 0, 1e3);
  if (root["depth_source"]) {
    if (!root["depth_source"].IsScalar()) throw Error(path + ": key depth_source must be a word");
    f.depth_source = root["depth_source"].Scalar();
    // Printable ASCII only: a control byte or a byte of another encoding does not come back the same
    // through the YAML writer (found by tests/fuzz/stage_calibration_fuzz.cpp).
    for (const char c : f.depth_source)
      if (c < 0x20 || c > 0x7e) throw Error(path + ": key depth_source must be printable ASCII text");
  }
  return f;
}

std::string beamModelYaml(const BeamFile& f) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  e << YAML::Comment("semvs-autofocus --beam-output; docs/stage-calibration.md");
  e << YAML::BeginMap;
  e << YAML::Key << "alpha_rad" << YAML::Value << f.alpha_rad;
  e << YAML::Key << "alpha_std_rad" << YAML::Value << f.alpha_std_rad;
  e << YAML::Key << "probe_diameter_m" << YAML::Value << f.probe_diameter_m;
  e << YAML::Key << "probe_diameter_std_m" << YAML::Value << f.probe_diameter_std_m;
  e << YAML::Key << "working_distance_m" << YAML::Value << f.working_distance_m;
  e << YAML::EndMap;
  return finish(e, "beam model");
}

void saveBeamModel(const BeamFile& f, const std::string& path) {
  writeFileAtomically(path, beamModelYaml(f));
}

BeamFile loadBeamModel(const std::string& path) {
  const YAML::Node root = loadMap(
      path, "beam model",
      {"alpha_rad", "alpha_std_rad", "probe_diameter_m", "probe_diameter_std_m", "working_distance_m"});
  BeamFile f;
  f.alpha_rad = number(path, root["alpha_rad"], "alpha_rad", 0, kBeamMaxHalfAngle, true);
  f.alpha_std_rad = number(path, root["alpha_std_rad"], "alpha_std_rad", 0, kBeamMaxHalfAngle);
  f.probe_diameter_m = number(path, root["probe_diameter_m"], "probe_diameter_m", 0, kBeamMaxProbeDiameter);
  f.probe_diameter_std_m =
      number(path, root["probe_diameter_std_m"], "probe_diameter_std_m", 0, kBeamMaxProbeDiameter);
  f.working_distance_m =
      number(path, root["working_distance_m"], "working_distance_m", 0, kBeamMaxWorkingDistance, true);
  return f;
}

}  // namespace semvs
