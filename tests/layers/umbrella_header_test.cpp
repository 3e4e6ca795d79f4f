// The umbrella header: it alone gives a program every module's declarations, and it lists every public
// header of the tree (a header added without a line there fails here, by name).
#include "semvs/semvs.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>

namespace semvs {
namespace {

namespace fs = std::filesystem;

std::set<std::string> publicHeaders() {
  const fs::path root = fs::path(SEMVS_SOURCE_DIR) / "include";
  std::set<std::string> headers;
  for (const auto& entry : fs::recursive_directory_iterator(root / "semvs")) {
    if (entry.is_regular_file() && entry.path().extension() == ".hpp")
      headers.insert(entry.path().lexically_relative(root).generic_string());
  }
  return headers;
}

std::set<std::string> umbrellaIncludes() {
  std::ifstream in(fs::path(SEMVS_SOURCE_DIR) / "include/semvs/semvs.hpp");
  std::stringstream text;
  text << in.rdbuf();
  const std::string s = text.str();
  const std::regex include_line(R"re(#include "(semvs/[^"]+)")re");
  std::set<std::string> included;
  for (std::sregex_iterator it(s.begin(), s.end(), include_line), end; it != end; ++it)
    included.insert((*it)[1]);
  return included;
}

TEST(UmbrellaHeader, IncludesEveryPublicHeaderAndNothingElse) {
  std::set<std::string> headers = publicHeaders();
  ASSERT_EQ(headers.erase("semvs/semvs.hpp"), 1u);
  ASSERT_GT(headers.size(), 40u) << "the public headers were not found under " << SEMVS_SOURCE_DIR;
  const std::set<std::string> included = umbrellaIncludes();
  for (const auto& h : headers) EXPECT_EQ(included.count(h), 1u) << "semvs/semvs.hpp does not include " << h;
  for (const auto& h : included)
    EXPECT_EQ(headers.count(h), 1u) << "semvs/semvs.hpp includes " << h << ", not a public header";
}

TEST(UmbrellaHeader, DeclaresWhatEveryModuleOffers) {
  // core
  EXPECT_TRUE(Status().isOk());
  // camera: the consumer's check of tests/package
  const ParallelProjection camera(8970.0 * 1000, 8970.0 * 1000, 512, 384);
  EXPECT_NEAR(camera.project(Eigen::Vector3d(1e-6, -2e-6, 5e-3)).x(), 512 + 8.97, 1e-9);
  // io
  const PatternSpec pattern;
  EXPECT_EQ(patternPoints(pattern).size(), static_cast<size_t>(pattern.cols * pattern.rows));
  // devices
  EXPECT_FALSE(parseSampleMotion("none").moving());
  // devices/sim, and the features type it returns
  const SemSettings sem;
  EXPECT_DOUBLE_EQ(beamModelFromSettings(sem).alpha, sem.aperture / (2 * sem.working_distance));
  // features
  EXPECT_EQ(sharpnessMeasureFromString(toString(SharpnessMeasure::kTenengrad)), SharpnessMeasure::kTenengrad);
  // control
  EXPECT_TRUE(twistTransform(vpHomogeneousMatrix()).isApprox(Matrix6d::Identity()));
  // autofocus
  FocusScale scale;
  scale.depth_of_field = 1e-4;
  EXPECT_NO_THROW(scale.validate());
  // calibration
  EXPECT_EQ(parseCameraModelKind("perspective"), CameraModelKind::kPerspective);
}

}  // namespace
}  // namespace semvs
