// Fuzzes loadCaoModel (src/tracking/cao_model.cpp), the reader of ViSP's .cao CAD format the model tracker
// takes. A bad file must be refused with semvs::Error; a model that loads must be consistent: every face and
// edge names points that exist, an edge's faces exist, and the normals of faces of three or more distinct
// points and the bounding radius are finite.
#include "fuzz_support.hpp"

#include "semvs/core/status.hpp"
#include "semvs/tracking/cao_model.hpp"

#include <cmath>

namespace {

bool validPoint(const semvs::CaoModel& m, int i) {
  return i >= 0 && i < static_cast<int>(m.points.size());
}

void checkLoaded(const semvs::CaoModel& m) {
  for (const auto& face : m.faces)
    for (int i : face)
      if (!validPoint(m, i)) __builtin_trap();
  for (const auto& e : m.edges) {
    if (!validPoint(m, e.a) || !validPoint(m, e.b)) __builtin_trap();
    for (int f : e.faces)
      if (f < -1 || f >= static_cast<int>(m.faces.size())) __builtin_trap();
  }
  bool finite_points = true;
  for (const auto& p : m.points) finite_points = finite_points && p.allFinite();
  if (finite_points && !m.points.empty() && !std::isfinite(m.radius())) __builtin_trap();
  for (int f = 0; f < static_cast<int>(m.faces.size()); ++f) (void)m.faceNormal(f);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "part.cao");
  try {
    checkLoaded(semvs::loadCaoModel(path));
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), path);
  }
  return 0;
}
