// The .cao loader: ViSP's cube loads with its 8 points, 6 faces and 12 edges; each malformed or
// unsupported file gives one line naming the file and the line.
#include "semvs/tracking/cao_model.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <string>

namespace semvs {
namespace {

const std::string kVispCube = "/usr/share/visp-images-data/ViSP-images/mbt/cube.cao";

TEST(CaoModel, VispCubeLoadsWithEightPointsSixFacesAndTwelveEdges) {
  const CaoModel m = loadCaoModel(kVispCube);
  EXPECT_EQ(m.points.size(), 8u);
  EXPECT_EQ(m.faces.size(), 6u);
  ASSERT_EQ(m.edges.size(), 12u);
  for (const auto& e : m.edges) {
    EXPECT_GE(e.faces[0], 0);
    EXPECT_GE(e.faces[1], 0);
  }
  EXPECT_NEAR(m.points[1].x(), -0.084, 1e-12);
  EXPECT_NEAR(m.radius(), 0.042 * std::sqrt(3.0), 1e-12);
}

TEST(CaoModel, CubeFaceNormalsPointOutward) {
  const CaoModel m = loadCaoModel(kVispCube);
  const Eigen::Vector3d centre(-0.042, 0.042, 0.042);
  for (int f = 0; f < 6; ++f) {
    const Eigen::Vector3d n = m.faceNormal(f);
    EXPECT_GT(n.dot(m.points[m.faces[f][0]] - centre), 0.04) << "face " << f;
  }
}

// A square given by four lines and a face from those lines: the loop is chained into point order.
TEST(CaoModel, FaceFromLinesIsChainedIntoPointOrder) {
  const std::string text =
      "V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4\n0 1\n2 3\n1 2\n3 0\n1\n4 0 2 1 3\n0\n0\n0\n";
  const CaoModel m = parseCaoModel(text, "square.cao");
  ASSERT_EQ(m.faces.size(), 1u);
  EXPECT_EQ(m.faces[0], (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(m.edges.size(), 4u);
  EXPECT_NEAR(m.faceNormal(0).z(), 1.0, 1e-12);
}

TEST(CaoModel, LineOutsideEveryFaceIsAnEdgeWithoutFaces) {
  const CaoModel m = parseCaoModel("V1\n2\n0 0 0\n1 0 0\n1\n0 1\n0\n0\n", "wire.cao");
  ASSERT_EQ(m.edges.size(), 1u);
  EXPECT_EQ(m.edges[0].faces[0], -1);
}

struct Malformed {
  const char* text;
  const char* expected;  // the whole message: file:line: what
};

class CaoModelMalformed : public ::testing::TestWithParam<Malformed> {};

TEST_P(CaoModelMalformed, GivesOneLineNamingFileAndLine) {
  const std::string message = test::errorOf([] { parseCaoModel(GetParam().text, "bad.cao"); });
  EXPECT_EQ(message, GetParam().expected);
  EXPECT_EQ(message.find('\n'), std::string::npos);
}

const char* const kSquarePoints = "V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n";

INSTANTIATE_TEST_SUITE_P(
    Files, CaoModelMalformed,
    ::testing::Values(
        Malformed{"V3\n", "bad.cao:1: expected the version line V1 or V2, got 'V3'"},
        Malformed{"", "bad.cao:1: unexpected end of file, expected the version line V1 or V2"},
        Malformed{"V1\n2\n0 0 0\n1 x 0\n",
                  "bad.cao:4: expected point 1's coordinates (a finite number), got 'x'"},
        Malformed{"V1\n2\n0 0 0\n1 0\n", "bad.cao:4: unexpected end of file, expected point 1's coordinates"},
        // Finite, but its radius (a squared distance) would not be: a fuzzer's input.
        Malformed{"V1\n2\n0 0 2e160\n1 0 0\n",
                  "bad.cao:3: expected point 0's coordinates within +-1000 m, got '2e160'"},
        Malformed{"V1\n2\n0 0 0\n1 0 0\n1\n0 2\n",
                  "bad.cao:6: expected line 0 (a point index) in [0, 1], got 2"},
        Malformed{"V1\n2\n0 0 0\n1 0 0\n1\n1 1\n", "bad.cao:6: line 0 joins point 1 to itself"},
        Malformed{"V1 # comment\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0\n0\n1\n4 0 1 2 # the last is missing\n",
                  "bad.cao:10: unexpected end of file, expected face from points 0 (a point index)"},
        Malformed{"V1\n3\n0 0 0\n1 0 0\n2 0 0\n0\n0\n1\n3 0 1 2\n",
                  "bad.cao:9: face from points 0 has no area"},
        Malformed{"V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0\n0\n1\n4 0 1 1 3\n",
                  "bad.cao:10: face from points 0 uses point 1 twice"},
        Malformed{"V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3\n0 1\n1 2\n3 0\n1\n3 0 1 2\n0\n",
                  "bad.cao:12: face from lines 0's lines do not form one closed loop"},
        Malformed{"V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0\n0\n1\n4 0 1 2 3\n1\n0 1 0.5\n",
                  "bad.cao:11: cylinders are not supported"},
        Malformed{"V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0\n0\n1\n4 0 1 2 3\n0\n2\n",
                  "bad.cao:12: circles are not supported"},
        Malformed{"V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0\n0\n1\n4 0 1 2 3\n0\n0\n7\n",
                  "bad.cao:13: unexpected '7' after the model's last section"},
        Malformed{"V1\nload(\"other.cao\")\n", "bad.cao:2: nested load() of another model is not supported"},
        Malformed{"V2\n2\n0 0 0\n1 0 0\n1\n0 1 name=edge\n",
                  "bad.cao:6: per-primitive option 'name=edge' is not supported"},
        Malformed{"V1\n1\n0 0 0\n0\n0\n0\n", "bad.cao:6: the model has no edge to track"}));

TEST(CaoModel, MissingFileErrorNamesThePath) {
  const std::string message = test::errorOf([] { loadCaoModel("/nonexistent/part.cao"); });
  EXPECT_NE(message.find("/nonexistent/part.cao"), std::string::npos) << message;
  EXPECT_EQ(message.find('\n'), std::string::npos);
}

TEST(CaoModel, SquarePointsWithoutSectionsAfterThemAreRefusedAtTheEnd) {
  const std::string message = test::errorOf([] { parseCaoModel(kSquarePoints, "sq.cao"); });
  EXPECT_EQ(message, "sq.cao:6: unexpected end of file, expected the number of 3D lines");
}

}  // namespace
}  // namespace semvs
