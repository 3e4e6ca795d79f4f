#include "semvs/tracking/cao_model.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>
#include <utility>

namespace semvs {
namespace {

struct Token {
  std::string text;
  int line = 0;
};

// Whitespace-separated tokens with their line numbers, comments removed.
std::vector<Token> tokenize(const std::string& text) {
  std::vector<Token> tokens;
  std::istringstream in(text);
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream words(line);
    std::string word;
    while (words >> word) tokens.push_back({word, number});
  }
  return tokens;
}

class Reader {
 public:
  Reader(std::vector<Token> tokens, std::string name, int last_line)
      : tokens_(std::move(tokens)), name_(std::move(name)), last_line_(last_line) {}

  bool atEnd() const { return next_ >= tokens_.size(); }
  int line() const { return atEnd() ? last_line_ : tokens_[next_].line; }

  [[noreturn]] void fail(int line, const std::string& what) const {
    throw Error(name_ + ":" + std::to_string(line) + ": " + what);
  }

  const Token& take(const std::string& expected) {
    if (atEnd()) fail(last_line_, "unexpected end of file, expected " + expected);
    const Token& t = tokens_[next_++];
    refuseUnsupported(t);
    return t;
  }

  long integer(const std::string& expected, long min, long max) {
    const Token& t = take(expected);
    char* end = nullptr;
    const long v = std::strtol(t.text.c_str(), &end, 10);
    if (end == t.text.c_str() || *end != '\0')
      fail(t.line, "expected " + expected + ", got '" + cut(t.text) + "'");
    if (v < min || v > max) {
      fail(t.line, "expected " + expected + " in [" + std::to_string(min) + ", " + std::to_string(max) +
                       "], got " + t.text);
    }
    return v;
  }

  // A finite number within +-limit (a part's coordinates: kMaxCoordinate).
  double real(const std::string& expected, double limit) {
    const Token& t = take(expected);
    char* end = nullptr;
    const double v = std::strtod(t.text.c_str(), &end);
    if (end == t.text.c_str() || *end != '\0' || !std::isfinite(v)) {
      fail(t.line, "expected " + expected + " (a finite number), got '" + cut(t.text) + "'");
    }
    if (std::abs(v) > limit) {
      std::ostringstream bound;
      bound << limit;
      fail(t.line, "expected " + expected + " within +-" + bound.str() + " m, got '" + cut(t.text) + "'");
    }
    return v;
  }

  void refuseUnsupported(const Token& t) const {
    if (t.text.rfind("load(", 0) == 0) fail(t.line, "nested load() of another model is not supported");
    if (t.text.find('=') != std::string::npos) {
      fail(t.line, "per-primitive option '" + cut(t.text) + "' is not supported");
    }
  }

 private:
  static std::string cut(const std::string& s) { return s.size() > 40 ? s.substr(0, 40) + "..." : s; }

  std::vector<Token> tokens_;
  std::size_t next_ = 0;
  std::string name_;
  int last_line_ = 1;
};

constexpr long kMaxCount = 1000000;
// A part a microscope sees is far smaller than a kilometre; the bound keeps every product of coordinates the
// tracker forms (the radius, the face normals, squared distances) finite, which 1e160 m would not.
constexpr double kMaxCoordinate = 1e3;

// The points of a face given by lines, in order: the lines must chain into one closed loop.
std::vector<int> chainLines(const std::vector<std::array<int, 2>>& lines, const std::vector<int>& ids) {
  std::vector<int> order{lines[ids[0]][0], lines[ids[0]][1]};
  std::vector<bool> used(ids.size(), false);
  used[0] = true;
  for (std::size_t step = 1; step < ids.size(); ++step) {
    bool found = false;
    for (std::size_t k = 1; k < ids.size() && !found; ++k) {
      if (used[k]) continue;
      const auto& l = lines[ids[k]];
      if (l[0] == order.back() || l[1] == order.back()) {
        used[k] = true;
        found = true;
        order.push_back(l[0] == order.back() ? l[1] : l[0]);
      }
    }
    if (!found) return {};
  }
  if (order.back() != order.front()) return {};
  order.pop_back();
  return order;
}

void addEdge(CaoModel& model, std::map<std::pair<int, int>, int>& index, int a, int b, int face) {
  const auto key = std::minmax(a, b);
  auto it = index.find(key);
  if (it == index.end()) {
    it = index.emplace(key, static_cast<int>(model.edges.size())).first;
    model.edges.push_back({a, b, {-1, -1}});
  }
  auto& faces = model.edges[it->second].faces;
  if (face < 0) return;
  if (faces[0] < 0) {
    faces[0] = face;
  } else if (faces[1] < 0 && faces[0] != face) {
    faces[1] = face;
  }
}

}  // namespace

Eigen::Vector3d CaoModel::faceNormal(int f) const {
  Eigen::Vector3d n = Eigen::Vector3d::Zero();
  const auto& face = faces[f];
  for (std::size_t i = 0; i < face.size(); ++i) {
    n += points[face[i]].cross(points[face[(i + 1) % face.size()]]);
  }
  return n.normalized();
}

double CaoModel::radius() const {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& p : points) c += p;
  c /= std::max<std::size_t>(points.size(), 1);
  double r = 0;
  for (const auto& p : points) r = std::max(r, (p - c).norm());
  return r;
}

CaoModel parseCaoModel(const std::string& text, const std::string& name) {
  int last_line = 1;
  for (char c : text) last_line += c == '\n';
  if (!text.empty() && text.back() == '\n') --last_line;
  Reader in(tokenize(text), name, last_line);
  CaoModel model;

  const int version_line = in.line();
  const Token& version = in.take("the version line V1 or V2");
  if (version.text != "V1" && version.text != "V2") {
    in.fail(version_line, "expected the version line V1 or V2, got '" + version.text + "'");
  }

  const long num_points = in.integer("the number of points", 0, kMaxCount);
  for (long i = 0; i < num_points; ++i) {
    Eigen::Vector3d p;
    for (int k = 0; k < 3; ++k)
      p[k] = in.real("point " + std::to_string(i) + "'s coordinates", kMaxCoordinate);
    model.points.push_back(p);
  }
  const auto pointIndex = [&](const std::string& what) {
    if (num_points == 0) in.fail(in.line(), what + " refers to a point but the model has none");
    return static_cast<int>(in.integer(what + " (a point index)", 0, num_points - 1));
  };

  std::vector<std::array<int, 2>> lines;
  const long num_lines = in.integer("the number of 3D lines", 0, kMaxCount);
  for (long i = 0; i < num_lines; ++i) {
    const int line = in.line();
    const std::string what = "line " + std::to_string(i);
    const int a = pointIndex(what), b = pointIndex(what);
    if (a == b) in.fail(line, what + " joins point " + std::to_string(a) + " to itself");
    lines.push_back({a, b});
  }

  std::map<std::pair<int, int>, int> edge_index;
  std::vector<bool> line_in_face(lines.size(), false);
  const auto addFace = [&](std::vector<int> ids, int line, const std::string& what) {
    for (std::size_t i = 0; i < ids.size(); ++i) {
      for (std::size_t j = i + 1; j < ids.size(); ++j) {
        if (ids[i] == ids[j]) in.fail(line, what + " uses point " + std::to_string(ids[i]) + " twice");
      }
    }
    model.faces.push_back(std::move(ids));
    const int f = static_cast<int>(model.faces.size()) - 1;
    Eigen::Vector3d n = Eigen::Vector3d::Zero();
    const auto& face = model.faces.back();
    for (std::size_t i = 0; i < face.size(); ++i) {
      n += model.points[face[i]].cross(model.points[face[(i + 1) % face.size()]]);
    }
    if (!(n.norm() > 0)) in.fail(line, what + " has no area");
    for (std::size_t i = 0; i < face.size(); ++i)
      addEdge(model, edge_index, face[i], face[(i + 1) % face.size()], f);
  };

  const long num_line_faces = in.integer("the number of faces from lines", 0, kMaxCount);
  for (long i = 0; i < num_line_faces; ++i) {
    const int line = in.line();
    const std::string what = "face from lines " + std::to_string(i);
    const long n = in.integer(what + "'s number of lines", 3, kMaxCount);
    std::vector<int> ids;
    for (long k = 0; k < n; ++k) {
      if (num_lines == 0) in.fail(in.line(), what + " refers to a line but the model has none");
      ids.push_back(static_cast<int>(in.integer(what + "'s line index", 0, num_lines - 1)));
      line_in_face[ids.back()] = true;
    }
    std::vector<int> order = chainLines(lines, ids);
    if (order.size() != ids.size()) in.fail(line, what + "'s lines do not form one closed loop");
    addFace(std::move(order), line, what);
  }

  const long num_point_faces = in.integer("the number of faces from points", 0, kMaxCount);
  for (long i = 0; i < num_point_faces; ++i) {
    const int line = in.line();
    const std::string what = "face from points " + std::to_string(i);
    const long n = in.integer(what + "'s number of points", 3, kMaxCount);
    std::vector<int> ids;
    for (long k = 0; k < n; ++k) ids.push_back(pointIndex(what));
    addFace(std::move(ids), line, what);
  }
  // Lines that bound no face are edges of their own (ViSP tracks them too).
  for (std::size_t i = 0; i < lines.size(); ++i) {
    if (!line_in_face[i]) addEdge(model, edge_index, lines[i][0], lines[i][1], -1);
  }

  // The cylinder and circle sections are optional in ViSP's files; when present they must be empty.
  if (!in.atEnd()) {
    const int line = in.line();
    if (in.integer("the number of cylinders", 0, kMaxCount) != 0)
      in.fail(line, "cylinders are not supported");
  }
  if (!in.atEnd()) {
    const int line = in.line();
    if (in.integer("the number of circles", 0, kMaxCount) != 0) in.fail(line, "circles are not supported");
  }
  if (!in.atEnd()) {
    const int line = in.line();
    in.fail(line, "unexpected '" + in.take("nothing").text + "' after the model's last section");
  }
  if (model.edges.empty()) in.fail(last_line, "the model has no edge to track");
  return model;
}

CaoModel loadCaoModel(const std::string& path) {
  return parseCaoModel(readInputFile(path, kMaxTextFileBytes, "CAD model"), path);
}

}  // namespace semvs
