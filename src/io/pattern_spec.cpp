#include "semvs/io/pattern_spec.hpp"
#include "semvs/io/yaml_document.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <sstream>

namespace semvs {
namespace {

std::string nodeText(const YAML::Node& n) {
  if (n.IsScalar()) return "'" + echoed(n.Scalar()) + "'";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a map";
  return "nothing";
}

// OpenCV's detectors: findChessboardCorners(SB) throws below 3 inner corners either way; findCirclesGrid
// needs 2 centres either way (1 x N is never found).
int minPatternSide(PatternSpec::Type type) {
  return type == PatternSpec::Type::kChessboard ? 3 : 2;
}

std::string sideRange(PatternSpec::Type type) {
  return "[" + std::to_string(minPatternSide(type)) + ", 200] (" +
         (type == PatternSpec::Type::kChessboard ? "inner corners of a chessboard" : "circle centres") + ")";
}

}  // namespace

void PatternSpec::validate() const {
  const int lo = minPatternSide(type);
  if (cols < lo || cols > 200)
    throw Error("pattern: cols must be an integer in " + sideRange(type) + ", got " + std::to_string(cols));
  if (rows < lo || rows > 200)
    throw Error("pattern: rows must be an integer in " + sideRange(type) + ", got " + std::to_string(rows));
  if (!(spacing > 0) || !std::isfinite(spacing)) {
    std::ostringstream s;
    s << "pattern: spacing must be a positive number of metres, got " << spacing;
    throw Error(s.str());
  }
}

PatternSpec loadPatternSpec(const std::string& path) {
  const std::string who = "pattern file '" + path + "'";
  const std::string text = readInputFile(path, kMaxTextFileBytes, "pattern");
  YAML::Node root;
  try {
    root = loadSingleYamlDocument(text, who);
  } catch (const YAML::Exception& e) {
    throw Error(who + ": not valid YAML (" + yamlErrorText(e) + ")");
  }
  if (!root.IsMap()) throw Error(who + ": expected a map with keys type, cols, rows, spacing");
  for (const auto& kv : root) {
    if (!kv.first.IsScalar())
      throw Error(who + ": expected keys type, cols, rows, spacing, got " + nodeText(kv.first));
    const std::string key = kv.first.Scalar();
    if (key != "type" && key != "cols" && key != "rows" && key != "spacing")
      throw Error(who + ": unknown key '" + echoed(key) + "' (expected type, cols, rows, spacing)");
  }
  auto need = [&](const char* key) {
    const YAML::Node n = root[key];
    if (!n) throw Error(who + ": missing key '" + key + "'");
    if (!n.IsScalar()) throw Error(who + ": key '" + key + "': expected a scalar, got " + nodeText(n));
    return n;
  };
  PatternSpec spec;
  const std::string type = need("type").Scalar();
  if (type == "chessboard") {
    spec.type = PatternSpec::Type::kChessboard;
  } else if (type == "circles") {
    spec.type = PatternSpec::Type::kCircles;
  } else {
    throw Error(who + ": key 'type': expected chessboard or circles, got '" + echoed(type) + "'");
  }
  auto integer = [&](const char* key) {
    const YAML::Node n = need(key);
    int v = 0;
    if (!YAML::convert<int>::decode(n, v))
      throw Error(who + ": key '" + key + "': expected an integer, got " + nodeText(n));
    if (v < minPatternSide(spec.type) || v > 200)
      throw Error(who + ": key '" + key + "': expected an integer in " + sideRange(spec.type) + ", got " +
                  std::to_string(v));
    return v;
  };
  spec.cols = integer("cols");
  spec.rows = integer("rows");
  const YAML::Node s = need("spacing");
  double spacing = 0;
  if (!YAML::convert<double>::decode(s, spacing))
    throw Error(who + ": key 'spacing': expected a number of metres, got " + nodeText(s));
  if (!std::isfinite(spacing))
    throw Error(who + ": key 'spacing': expected a finite number, got " + nodeText(s));
  if (!(spacing > 0))
    throw Error(who + ": key 'spacing': expected a positive number of metres, got " + nodeText(s));
  spec.spacing = spacing;
  return spec;
}

std::vector<cv::Point3d> patternPoints(const PatternSpec& spec) {
  spec.validate();
  std::vector<cv::Point3d> pts;
  pts.reserve(static_cast<size_t>(spec.cols) * spec.rows);
  for (int j = 0; j < spec.rows; ++j)
    for (int i = 0; i < spec.cols; ++i)
      pts.emplace_back((i - (spec.cols - 1) / 2.0) * spec.spacing,
                       -(j - (spec.rows - 1) / 2.0) * spec.spacing, 0.0);
  return pts;
}

}  // namespace semvs
