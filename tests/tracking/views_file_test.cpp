// The views file of the CAD-model tracker: inline parallel and perspective cameras, a camera file through
// the calibration module's loader, world_from_camera as StagePose, and one-line errors naming the file and
// the key for missing keys, non-finite numbers, values out of bounds and unknown keys.
#include "semvs/tracking/views_file.hpp"
#include "semvs/calibration/camera_file.hpp"
#include "semvs/core/pose.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

namespace semvs {
namespace {

const std::string kTwoViews =
    "cameras:\n"
    "  - name: left\n"
    "    model: parallel\n"
    "    image_size: [640, 480]\n"
    "    px: 1.5e5\n"
    "    py: 1.4e5\n"
    "    u0: 320\n"
    "    v0: 240\n"
    "    distortion: {k: 1e-9, skew: 0.002}\n"
    "    world_from_camera: [0.007, 0, 0.007, 135, 0, -90]\n"
    "  - model: perspective\n"
    "    image_size: [800, 600]\n"
    "    px: 900\n"
    "    py: 910\n"
    "    u0: 400\n"
    "    v0: 300\n"
    "    world_from_camera: [0, 0, -0.2, 0, 0, 0]\n";

CameraModel readCameraFile(const std::string& path, unsigned width, unsigned height) {
  CameraFileOptions o;
  o.width = width;
  o.height = height;
  return loadCameraModel(path, o);
}

std::string errorIn(const std::string& text) {
  return test::errorOf([&] { parseViewsFile(text, "views.yaml", "", readCameraFile); });
}

// The two-view file with one line replaced.
std::string withLine(const std::string& from, const std::string& to) {
  std::string text = kTwoViews;
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

TEST(ViewsFile, InlineCamerasGiveTheirModelsSizesAndWorldPoses) {
  const ViewsFile f = parseViewsFile(kTwoViews, "views.yaml", "");
  ASSERT_EQ(f.views.size(), 2u);
  EXPECT_EQ(f.views[0].name, "left");
  EXPECT_EQ(f.views[1].name, "cam1");
  EXPECT_EQ(f.views[0].camera.kind, CameraModelKind::kParallel);
  EXPECT_EQ(f.views[0].camera.width, 640u);
  EXPECT_DOUBLE_EQ(f.views[0].camera.py, 1.4e5);
  EXPECT_DOUBLE_EQ(f.views[0].camera.distortion.k, 1e-9);
  EXPECT_DOUBLE_EQ(f.views[0].camera.distortion.skew, 0.002);
  EXPECT_EQ(f.views[0].camera.distortion.s1, 0);
  EXPECT_EQ(f.views[1].camera.kind, CameraModelKind::kPerspective);
  EXPECT_EQ(f.views[1].camera.height, 600u);
  const StagePose expected{0.007, 0, 0.007, 135, 0, -90};
  const vpHomogeneousMatrix M = toHomogeneous(expected);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(f.views[0].wMc[r][c], M[r][c], 1e-12);
  }
  const auto cams = f.trackingCameras();
  ASSERT_EQ(cams.size(), 2u);
  EXPECT_TRUE(std::holds_alternative<ParallelProjection>(cams[0].model));
  EXPECT_TRUE(std::holds_alternative<PerspectiveProjection>(cams[1].model));
  // cMw is the inverse of world_from_camera: the camera's centre maps to its origin.
  const vpColVector o = cams[0].cMw * vpColVector({0.007, 0, 0.007, 1.0});
  EXPECT_NEAR(std::hypot(o[0], std::hypot(o[1], o[2])), 0, 1e-12);
  // A point 10 mm in front of the camera along its axis.
  const Eigen::Vector2d uv = projectPoint(cams[1].model, Eigen::Vector3d(0, 0, 0.01));
  EXPECT_NEAR(uv.x(), 400, 1e-9);
}

TEST(ViewsFile, CameraFileIsReadRelativeToTheViewsFileWithItsSize) {
  const std::string dir = test::scratchDirectory("views_file");
  test::writeFile(dir + "/calib.yaml",
                  "model: parallel\nimage_size: [320, 240]\npx: 2.0e5\npy: 2.0e5\nu0: 160\nv0: 120\n"
                  "distortion: {model: none, k: 0, skew: 0, s1: 0, s2: 0}\nrms_px: 0.1\n");
  test::writeFile(
      dir + "/views.yaml",
      "cameras:\n  - name: sem\n    camera_file: calib.yaml\n    world_from_camera: [0, 0, 0, 180, 0, 0]\n");
  const ViewsFile f = loadViewsFile(dir + "/views.yaml", readCameraFile);
  ASSERT_EQ(f.views.size(), 1u);
  EXPECT_EQ(f.views[0].camera_file, dir + "/calib.yaml");
  EXPECT_DOUBLE_EQ(f.views[0].camera.px, 2.0e5);
  EXPECT_EQ(f.views[0].camera.width, 320u);
  // A size other than the file's is refused by the camera file's loader, named under the key.
  test::writeFile(dir + "/other.yaml",
                  "cameras:\n  - camera_file: calib.yaml\n    image_size: [640, 480]\n"
                  "    world_from_camera: [0, 0, 0, 0, 0, 0]\n");
  const std::string e = test::errorOf([&] { loadViewsFile(dir + "/other.yaml", readCameraFile); });
  EXPECT_EQ(e.rfind(dir + "/other.yaml: cameras[0].camera_file: ", 0), 0u) << e;
  // Without a loader a camera file cannot be read.
  EXPECT_EQ(
      test::errorOf([&] { loadViewsFile(dir + "/views.yaml"); }),
      dir + "/views.yaml: cameras[0].camera_file: expected inline intrinsics (no camera-file reader here)");
}

TEST(ViewsFile, BadValuesAreNamedInOneLineWithFileAndKey) {
  EXPECT_EQ(errorIn(withLine("    px: 1.5e5\n", "")),
            "views.yaml: cameras[0].px: expected a positive number of pixels per metre (missing key)");
  EXPECT_EQ(errorIn(withLine("    px: 1.5e5\n", "    px: .nan\n")),
            "views.yaml: cameras[0].px: expected a positive number of pixels per metre");
  EXPECT_EQ(errorIn(withLine("    px: 900\n", "    px: -900\n")),
            "views.yaml: cameras[1].px: expected a positive number of pixels");
  EXPECT_EQ(errorIn(withLine("    u0: 320\n", "    u0: .inf\n")),
            "views.yaml: cameras[0].u0: expected a finite principal point column, pixels");
  EXPECT_EQ(errorIn(withLine("[640, 480]", "[640, 0]")),
            "views.yaml: cameras[0].image_size: expected [width, height], integers in [1, 8192] px");
  EXPECT_EQ(
      errorIn(withLine("[0, 0, -0.2, 0, 0, 0]", "[0, 0, -0.2, 0, 0]")),
      "views.yaml: cameras[1].world_from_camera: expected [x, y, z, rx, ry, rz]: metres within 10 m and "
      "degrees within 360, finite");
  EXPECT_NE(errorIn(withLine("[0, 0, -0.2, 0, 0, 0]", "[0, 0, -0.2, 0, 400, 0]")).find("world_from_camera"),
            std::string::npos);
  EXPECT_NE(errorIn(withLine("[0, 0, -0.2, 0, 0, 0]", "[0, 0, .nan, 0, 0, 0]"))
                .find("cameras[1].world_from_camera"),
            std::string::npos);
  EXPECT_EQ(
      errorIn(withLine("    world_from_camera: [0, 0, -0.2, 0, 0, 0]\n", "")),
      "views.yaml: cameras[1].world_from_camera: expected [x, y, z, rx, ry, rz]: metres within 10 m and "
      "degrees within 360, finite (missing key)");
  EXPECT_EQ(errorIn(withLine("model: perspective", "model: fisheye")),
            "views.yaml: cameras[1].model: expected parallel or perspective");
  EXPECT_EQ(errorIn(withLine("    v0: 300\n", "    v0: 300\n    focal: 3\n"))
                .rfind("views.yaml: cameras[1].focal: unknown key (known: ", 0),
            0u);
  EXPECT_EQ(errorIn(withLine("{k: 1e-9, skew: 0.002}", "{k: .nan}")),
            "views.yaml: cameras[0].distortion.k: expected a finite number");
  EXPECT_EQ(errorIn(withLine("  - model: perspective\n", "  - name: left\n    model: perspective\n")),
            "views.yaml: cameras[1].name: expected a name no other camera has ('left' twice)");
  EXPECT_EQ(errorIn("cameras: []\n"), "views.yaml: cameras: expected a non-empty list of cameras");
  EXPECT_EQ(errorIn("views: 3\n").rfind("views.yaml: views: unknown key (known: ", 0), 0u);
  EXPECT_EQ(errorIn("cameras: [3]\n"), "views.yaml: cameras[0]: expected a map of camera keys");
  EXPECT_EQ(errorIn("cameras: [\n").rfind("views.yaml: not valid YAML (line ", 0), 0u);
}

// A key or a parser message holding a carriage return or a newline (as a fuzzer found) is still shown on one
// line: a raw CR would overwrite the terminal's line with what follows it.
TEST(ViewsFile, ControlCharactersOfTheInputStayOutOfTheOneLineMessage) {
  const std::string unknown = errorIn(withLine("    v0: 300\n", "    v0: 300\n    \"fo\\rcal\": 3\n"));
  EXPECT_EQ(unknown.rfind("views.yaml: cameras[1].fo cal: unknown key (known: ", 0), 0u) << unknown;
  // yaml-cpp's message for a control character and a NUL in a key ends in "unknown escape character: " and a
  // raw newline.
  const std::string yaml = errorIn(std::string("cameras: []\nalp\x01\0\n", 18));
  EXPECT_EQ(yaml.rfind("views.yaml: not valid YAML (line ", 0), 0u) << yaml;
  EXPECT_EQ(unknown.find_first_of("\r\n"), std::string::npos) << unknown;
  EXPECT_EQ(yaml.find_first_of("\r\n"), std::string::npos) << yaml;
}

// A list or a map as a key (a fuzzer's finding) was converted to a string and escaped the loader as a
// yaml-cpp exception that names no file.
TEST(ViewsFile, AKeyThatIsAListIsRefusedNamingTheFile) {
  EXPECT_EQ(errorIn("? [a]\n: 1\ncameras: []\n").rfind("views.yaml: ?: expected a key that is a name", 0), 0u)
      << errorIn("? [a]\n: 1\ncameras: []\n");
  EXPECT_EQ(errorIn(withLine("    v0: 300\n", "    v0: 300\n    ? {k: 1}\n    : 3\n"))
                .rfind("views.yaml: cameras[1].?: expected a key that is a name", 0),
            0u);
}

}  // namespace
}  // namespace semvs
