// semvs-servo --camera FILE: the servo's model of the SEM camera from a calibration file. A calib.yaml with
// the scene's own intrinsics gives the run the scene gives; a camera for other frames, or a perspective one,
// is one line on stderr and exit 2; a bad file is one line naming it and exit 1.
#include "cli_test_support.hpp"
#include "semvs/io/scene.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <fstream>

namespace semvs {
namespace {

class ServoCameraCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory("ServoCameraCli");
    scene_ = loadScene(test::dataPath("scenes/default.yaml"));
  }
  // calib.yaml with the scene's own intrinsics (what the servo takes from the scene), at `width` x `height`.
  std::string sceneCalibration(unsigned width, unsigned height,
                               CameraModelKind kind = CameraModelKind::kParallel, double px_scale = 1) {
    return test::writeCalibration(dir_ + "/calib" + std::to_string(files_++) + ".yaml", kind, width, height,
                                  px_scale * scene_.sem.pxPerMetre(), scene_.sem.pyPerMetre());
  }
  test::CommandResult servo(const std::string& args) {
    return test::runCommand("timeout 300 " + test::app("semvs-servo") + " --scene " +
                            test::dataPath("scenes/default.yaml") + " " + args);
  }
  std::string dir_;
  Scene scene_;
  int files_ = 0;
};

// Five iterations (through the first coarse rungs) of the deterministic simulation: every number of the
// summary equal, only the camera's source differs.
TEST_F(ServoCameraCli, SceneIntrinsicsFromAFileGiveTheSameRun) {
  const std::string calib = sceneCalibration(scene_.sem.width, scene_.sem.height);
  const std::string a = dir_ + "/scene.json", b = dir_ + "/file.json";
  const test::CommandResult ra = servo("--max-iterations 5 --json " + a);
  const test::CommandResult rb = servo("--max-iterations 5 --json " + b + " --camera " + calib);
  EXPECT_EQ(ra.exit_code, rb.exit_code) << ra.err << rb.err;
  nlohmann::json ja = nlohmann::json::parse(test::readFile(a), nullptr, false);
  nlohmann::json jb = nlohmann::json::parse(test::readFile(b), nullptr, false);
  ASSERT_TRUE(ja.is_object() && jb.is_object()) << ra.err << rb.err;
  EXPECT_EQ(ja["camera_source"], "scene");
  EXPECT_EQ(jb["camera_source"], calib);
  EXPECT_EQ(ja["camera"], jb["camera"]);
  EXPECT_EQ(ja["iterations"].get<int>(), 5);
  test::expectSameSummaryBut(ja, jb, {"camera_source"});
  // The printed iterations too.
  EXPECT_EQ(ra.out, rb.out);
}

// The file is what the servo uses: other intrinsics (px 20 % larger) give another run.
TEST_F(ServoCameraCli, OtherIntrinsicsInTheFileChangeTheRun) {
  const std::string same = sceneCalibration(scene_.sem.width, scene_.sem.height);
  const std::string other =
      sceneCalibration(scene_.sem.width, scene_.sem.height, CameraModelKind::kParallel, 1.2);
  const std::string a = dir_ + "/same.json", b = dir_ + "/other.json";
  const test::CommandResult ra = servo("--max-iterations 2 --json " + a + " --camera " + same);
  const test::CommandResult rb = servo("--max-iterations 2 --json " + b + " --camera " + other);
  const nlohmann::json ja = nlohmann::json::parse(test::readFile(a), nullptr, false);
  const nlohmann::json jb = nlohmann::json::parse(test::readFile(b), nullptr, false);
  ASSERT_TRUE(ja.is_object() && jb.is_object()) << ra.err << rb.err;
  EXPECT_NE(jb["camera"].get<std::string>().find("px 10764000 px/m"), std::string::npos) << jb["camera"];
  EXPECT_NE(ra.out, rb.out);
}

TEST_F(ServoCameraCli, CameraForOtherFramesIsUsage) {
  const std::string calib = sceneCalibration(640, 480);
  test::expectOneLine(servo("--camera " + calib), 2,
                      calib + ": the camera is for 640x480 images, the microscope's frames are 1024x768");
}

TEST_F(ServoCameraCli, PerspectiveCameraIsUsage) {
  const std::string calib = sceneCalibration(1024, 768, CameraModelKind::kPerspective);
  test::expectOneLine(servo("--camera " + calib), 2, calib + ": a perspective camera");
}

TEST_F(ServoCameraCli, BadCameraFileIsOneLineNamingIt) {
  const std::string path = dir_ + "/bad.yaml";
  test::writeFile(path, "model: parallel\n");
  test::expectOneLine(servo("--camera " + path), 1, path + ": ");
}

TEST_F(ServoCameraCli, MissingCameraFileIsUsage) {
  test::expectOneLine(servo("--camera " + dir_ + "/none.yaml"), 2, dir_ + "/none.yaml");
}

}  // namespace
}  // namespace semvs
