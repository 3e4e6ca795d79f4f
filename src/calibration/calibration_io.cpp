#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/view_outliers.hpp"
#include "semvs/io/yaml_document.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/atomic_file.hpp"
#include "semvs/io/input_file.hpp"

#include <visp3/core/vpXmlParserCamera.h>

#include <yaml-cpp/yaml.h>
#include <nlohmann/json.hpp>

#include <unistd.h>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>

namespace semvs {

namespace fs = std::filesystem;

namespace {

// The ViSP file's name is written back into YAML and used to open a file: a control character or a byte
// sequence that is not UTF-8 would not survive the round trip (YAML streams are Unicode), so it is refused.
bool isPrintableUtf8(const std::string& s) {
  for (std::size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c < 0x20 || c == 0x7f) return false;
    const std::size_t n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xe ? 3 : (c >> 3) == 0x1e ? 4 : 0;
    if (n == 0 || i + n > s.size()) return false;
    for (std::size_t k = 1; k < n; ++k)
      if ((static_cast<unsigned char>(s[i + k]) >> 6) != 0x2) return false;
    i += n;
  }
  return true;
}

}  // namespace

CalibrationFile CalibrationFile::from(const CalibrationResult& r, double magnification) {
  CalibrationFile f;
  f.model = r.model;
  f.width = r.width;
  f.height = r.height;
  f.px = r.px;
  f.py = r.py;
  f.u0 = r.u0;
  f.v0 = r.v0;
  f.distortion_model = r.distortion_model;
  f.distortion = r.distortion;
  f.rms_px = r.rms_px;
  f.magnification = magnification;
  return f;
}

void saveCalibrationYaml(const CalibrationFile& f, const std::string& path) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  e << YAML::Comment("semvs-calibrate output; docs/calibration.md");
  e << YAML::BeginMap;
  e << YAML::Key << "model" << YAML::Value << toString(f.model);
  e << YAML::Key << "image_size" << YAML::Value << YAML::Flow << YAML::BeginSeq << f.width << f.height
    << YAML::EndSeq;
  e << YAML::Key << "px" << YAML::Value << f.px;
  e << YAML::Key << "py" << YAML::Value << f.py;
  e << YAML::Key << "px_unit" << YAML::Value
    << (f.model == CameraModelKind::kParallel ? "pixels per metre" : "pixels");
  e << YAML::Key << "u0" << YAML::Value << f.u0;
  e << YAML::Key << "v0" << YAML::Value << f.v0;
  e << YAML::Key << "distortion" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "model" << YAML::Value << toString(f.distortion_model);
  e << YAML::Key << "k" << YAML::Value << f.distortion.k;
  e << YAML::Key << "skew" << YAML::Value << f.distortion.skew;
  e << YAML::Key << "s1" << YAML::Value << f.distortion.s1;
  e << YAML::Key << "s2" << YAML::Value << f.distortion.s2;
  e << YAML::EndMap;
  e << YAML::Key << "rms_px" << YAML::Value << f.rms_px;
  if (f.magnification > 0) e << YAML::Key << "magnification" << YAML::Value << f.magnification;
  if (!f.visp_xml.empty()) {
    if (!isPrintableUtf8(f.visp_xml))
      throw Error(path + ": the ViSP file name has a control character or is not UTF-8");
    e << YAML::Key << "visp_xml" << YAML::Value << f.visp_xml;
  }
  e << YAML::EndMap;
  if (!e.good()) throw Error(path + ": cannot format the calibration (" + e.GetLastError() + ")");
  writeFileAtomically(path, std::string(e.c_str()) + "\n");
}

CalibrationFile loadCalibrationYaml(const std::string& path) {
  const std::string content = readInputFile(path, kMaxTextFileBytes, "calibration");
  YAML::Node root;
  try {
    root = loadSingleYamlDocument(content, path);
  } catch (const YAML::Exception& ex) {
    throw Error(path + ": not valid YAML (" + yamlErrorText(ex) + ")");
  }
  if (!root.IsMap()) throw Error(path + ": expected a map of calibration keys");
  auto num = [&](const YAML::Node& parent, const std::string& key, const std::string& where) {
    const YAML::Node n = parent[key];
    if (!n) throw Error(path + ": missing key " + where + key);
    if (n.IsNull()) throw Error(path + ": key " + where + key + " has an empty value, expected a number");
    double v;
    if (!n.IsScalar() || !YAML::convert<double>::decode(n, v))
      throw Error(path + ": key " + where + key + " is not a number");
    if (!std::isfinite(v)) throw Error(path + ": key " + where + key + " is not finite");
    return v;
  };
  auto text = [&](const YAML::Node& parent, const std::string& key, const std::string& where) {
    const YAML::Node n = parent[key];
    if (!n || !n.IsScalar()) throw Error(path + ": missing key " + where + key);
    return n.Scalar();
  };
  const std::set<std::string> known = {"model",   "image_size", "px",         "py",     "px_unit",
                                       "u0",      "v0",         "distortion", "rms_px", "magnification",
                                       "visp_xml"};
  for (const auto& kv : root) {
    if (!kv.first.IsScalar()) throw Error(path + ": a key is not a plain name (a list, a map or null)");
    if (!known.count(kv.first.Scalar())) throw Error(path + ": unknown key " + echoed(kv.first.Scalar()));
  }
  CalibrationFile f;
  try {
    f.model = parseCameraModelKind(text(root, "model", ""));
  } catch (const Error& e) {
    throw Error(path + ": key model: " + e.what());
  }
  const YAML::Node size = root["image_size"];
  if (!size || !size.IsSequence() || size.size() != 2)
    throw Error(path + ": key image_size must be [width, height]");
  if (!YAML::convert<unsigned>::decode(size[0], f.width) ||
      !YAML::convert<unsigned>::decode(size[1], f.height) || f.width == 0 || f.height == 0 ||
      f.width > 65535 || f.height > 65535)
    throw Error(path + ": key image_size must be [width, height] in pixels, each in [1, 65535]");
  f.px = num(root, "px", "");
  f.py = num(root, "py", "");
  f.u0 = num(root, "u0", "");
  f.v0 = num(root, "v0", "");
  if (!(f.px > 0) || !(f.py > 0)) throw Error(path + ": px and py must be > 0");
  const YAML::Node d = root["distortion"];
  if (!d || !d.IsMap()) throw Error(path + ": missing key distortion");
  try {
    f.distortion_model = parseDistortionModel(text(d, "model", "distortion."));
  } catch (const Error& e) {
    throw Error(path + ": key distortion.model: " + e.what());
  }
  f.distortion = Distortion{num(d, "k", "distortion."), num(d, "skew", "distortion."),
                            num(d, "s1", "distortion."), num(d, "s2", "distortion.")};
  f.rms_px = num(root, "rms_px", "");
  if (root["magnification"]) f.magnification = num(root, "magnification", "");
  if (root["visp_xml"]) {
    f.visp_xml = text(root, "visp_xml", "");
    if (f.visp_xml.empty() || !isPrintableUtf8(f.visp_xml))
      throw Error(path + ": key visp_xml must be a file name of printable UTF-8 characters");
  }
  return f;
}

void saveVispCameraXml(const CalibrationResult& r, const std::string& path, const std::string& camera_name) {
  if (r.model != CameraModelKind::kPerspective)
    throw Error(path + ": a ViSP camera file needs the perspective model, not " +
                std::string(toString(r.model)));
  // vpXmlParserCamera writes in place (and adds to an existing file): let it write a fresh temporary file
  // in the same directory, then publish that atomically.
  const fs::path target(path);
  const fs::path tmp = target.parent_path() /
                       ("." + target.filename().string() + ".visp" + std::to_string(::getpid()) + ".xml");
  std::error_code ec;
  fs::remove(tmp, ec);
  const bool full = r.distortion.skew != 0 || r.distortion.s1 != 0 || r.distortion.s2 != 0;
  const std::string info = full ? "semvs: ViSP has no skew or spiral distortion terms; the model without "
                                  "distortion is written, the full model is in the calibration YAML"
                                : "semvs-calibrate, rms " + std::to_string(r.rms_px) + " px";
  vpXmlParserCamera parser;
  const PerspectiveProjection cam(r.px, r.py, r.u0, r.v0);
  int status = parser.save(cam.toVisp(), tmp.string(), camera_name, r.width, r.height, info);
  if (status == vpXmlParserCamera::SEQUENCE_OK && !full && r.distortion.k != 0)
    status =
        parser.save(r.perspective().toVispWithDistortion(), tmp.string(), camera_name, r.width, r.height);
  if (status != vpXmlParserCamera::SEQUENCE_OK) {
    fs::remove(tmp, ec);
    throw Error(path + ": cannot write the ViSP camera file");
  }
  std::ifstream in(tmp, std::ios::binary);
  const std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  in.close();
  fs::remove(tmp, ec);
  if (content.empty()) throw Error(path + ": cannot write the ViSP camera file (empty)");
  writeFileAtomically(path, content);
}

namespace {

nlohmann::json number(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

nlohmann::json summaryJson(const CalibrationResult& r) {
  nlohmann::json j;
  j["model"] = toString(r.model);
  j["px"] = number(r.px);
  j["py"] = number(r.py);
  j["u0"] = r.model == CameraModelKind::kParallel ? nlohmann::json(nullptr) : number(r.u0);
  j["v0"] = r.model == CameraModelKind::kParallel ? nlohmann::json(nullptr) : number(r.v0);
  j["rms_px"] = number(r.rms_px);
  j["sum_squared_residuals_px2"] = number(r.sumSquaredResiduals());
  j["num_parameters"] = r.num_parameters;
  j["num_observations"] = r.num_observations;
  nlohmann::json rel;
  for (const auto& p : r.intrinsics) rel[p.name] = number(p.std / std::abs(p.value));
  j["relative_std"] = rel;
  j["covariance"] = r.summary.covariance_message;
  return j;
}

}  // namespace

std::string calibrationReportJson(const CalibrationResult& r, const ModelComparison* comparison,
                                  double magnification) {
  nlohmann::json j = summaryJson(r);
  j["px_unit"] = r.model == CameraModelKind::kParallel ? "pixels per metre" : "pixels";
  j["image_size"] = {r.width, r.height};
  if (r.model == CameraModelKind::kParallel) j["distortion_centre"] = {r.u0, r.v0};
  j["distortion_model"] = toString(r.distortion_model);
  j["distortion"] = {
      {"k", r.distortion.k}, {"skew", r.distortion.skew}, {"s1", r.distortion.s1}, {"s2", r.distortion.s2}};
  nlohmann::json significant = nlohmann::json::object();
  for (const auto& p : r.distortion_terms) significant[p.name] = p.significant;
  j["distortion_significant"] = significant;
  if (magnification > 0) {
    j["magnification"] = magnification;
    j["px_over_M"] = r.px / magnification;
    j["py_over_M"] = r.py / magnification;
    if (r.model == CameraModelKind::kParallel) {
      j["px_over_M_px_per_um"] = r.px / magnification * 1e-6;
      j["py_over_M_px_per_um"] = r.py / magnification * 1e-6;
    }
  }
  nlohmann::json std_j = nlohmann::json::object();
  for (const auto& p : r.intrinsics) std_j[p.name] = number(p.std);
  for (const auto& p : r.distortion_terms) std_j[p.name] = number(p.std);
  j["std"] = std_j;
  nlohmann::json views = nlohmann::json::array();
  const ViewOutliers outliers = findOutlierViews(r);
  for (size_t i = 0; i < r.views.size(); ++i) {
    const ViewResult& v = r.views[i];
    nlohmann::json jv;
    jv["image"] = v.name;
    jv["used"] = v.used;
    jv["outlier"] = outliers.contains(i);  // rms above 3 x the median of the used views' (view_outliers.hpp)
    if (!v.used) {
      jv["reason"] = v.reason;
      jv["rms_px"] = nullptr;
      jv["pose"] = nullptr;
    } else {
      jv["rms_px"] = number(v.rms_px);
      const StagePose p = toStagePose(v.cMo);
      jv["pose"] = {p.x, p.y, p.z, p.rx_deg, p.ry_deg, p.rz_deg};
      // Left-perturbation tangent: metres, then degrees about the camera axes.
      jv["pose_std"] = {
          number(v.pose_std(0)),
          number(v.pose_std(1)),
          r.model == CameraModelKind::kParallel ? nlohmann::json(nullptr) : number(v.pose_std(2)),
          number(rad2deg(v.pose_std(3))),
          number(rad2deg(v.pose_std(4))),
          number(rad2deg(v.pose_std(5)))};
      nlohmann::json pts = nlohmann::json::array();
      for (const auto& q : v.points) pts.push_back({q.x(), q.y()});
      jv["points_px"] = pts;  // the detections, in pattern point order
    }
    views.push_back(jv);
  }
  j["views"] = views;
  j["solver"] = {{"linear_start", r.summary.linear_start},
                 {"iterations", r.summary.iterations},
                 {"initial_cost", number(r.summary.initial_cost)},
                 {"final_cost", number(r.summary.final_cost)},
                 {"termination", r.summary.termination},
                 {"converged", r.summary.converged},
                 {"seconds", r.summary.solve_seconds},
                 {"notes", r.summary.notes}};
  if (comparison) {
    nlohmann::json c;
    c["chosen"] = toString(comparison->chosen);
    c["reason"] = comparison->reason;
    c["parallel"] = summaryJson(comparison->parallel);
    c["perspective"] = comparison->perspective_ok
                           ? summaryJson(comparison->perspective)
                           : nlohmann::json({{"failure", comparison->perspective_failure}});
    c["f_statistic"] = number(comparison->f_statistic);
    c["perspective_focal_relative_std"] = number(comparison->focal_relative_std);
    c["perspective_depth_relative_std"] = number(comparison->depth_relative_std);
    j["model_comparison"] = c;
  }
  return j.dump(2) + "\n";
}

}  // namespace semvs
