// semvs-calibrate-stage on the simulated SmarPod and SEM: the recovered cMf against the simulator's truth,
// and against ViSP's vpHandEyeCalibration::calibrate on the same views (eye-to-hand: ViSP's rMe given as the
// inverse, pMf, so that its eMc is fMc). ViSP gets each view's rotation and x-y translation from the same
// detections and the same calibrated camera (parallelViewPoses, the mirror branch nearest the truth) and
// the depth it cannot see under parallel projection from the truth, so it is not handicapped by either.
#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/camera_file.hpp"
#include "semvs/calibration/stage_calibration.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <visp3/vision/vpHandEyeCalibration.h>

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <cstdio>

namespace semvs {
namespace {

vpHomogeneousMatrix matrixFrom(const nlohmann::json& j) {
  vpHomogeneousMatrix M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M[r][c] = j[r][c].get<double>();
  return M;
}

double rotationErrorDeg(const vpHomogeneousMatrix& a, const vpHomogeneousMatrix& b) {
  const Eigen::Matrix3d R = toEigen(a).topLeftCorner<3, 3>().transpose() * toEigen(b).topLeftCorner<3, 3>();
  return rad2deg(Eigen::AngleAxisd(R).angle());
}

double xyErrorM(const vpHomogeneousMatrix& a, const vpHomogeneousMatrix& b) {
  return std::hypot(a[0][3] - b[0][3], a[1][3] - b[1][3]);
}

struct Errors {
  double rotation_deg = 0, xy_m = 0, z_m = 0;
};

class StageCalibrationRegression : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = test::scratchDirectory("StageCalibrationRegression"); }

  // Runs the tool on the default scene (stage at zero) with `cMf` in the scene if given; fills the report.
  void calibrate(const std::optional<StagePose>& cMf) {
    Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
    scene.stage.initial_pose = StagePose();
    scene.stage.sem_from_stage_base = cMf;
    const std::string scene_file = dir_ + "/scene.yaml";
    saveScene(scene, scene_file);
    truth_ = semFromStageBase(loadScene(scene_file));
    CalibrationFile f;
    f.model = CameraModelKind::kParallel;
    f.width = scene.sem.width, f.height = scene.sem.height;
    f.px = scene.sem.pxPerMetre(), f.py = scene.sem.pyPerMetre();
    f.u0 = (f.width - 1) / 2.0, f.v0 = (f.height - 1) / 2.0;
    f.rms_px = 0.1;
    camera_file_ = dir_ + "/calib.yaml";
    saveCalibrationYaml(f, camera_file_);
    const std::string stage_file = dir_ + "/stage.yaml", report = dir_ + "/report.json";
    const test::CommandResult r = test::runCommand(
        "timeout 300 " + test::app("semvs-calibrate-stage") + " --scene " + scene_file + " --camera " +
        camera_file_ + " --pattern " + test::dataPath("patterns/chessboard_9x7_5um.yaml") + " --output " +
        stage_file + " --report " + report);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    report_ = nlohmann::json::parse(test::readFile(report));
    file_ = loadStageCalibration(stage_file);
    std::printf("%s", r.out.c_str());
  }

  Errors ours() const {
    const vpHomogeneousMatrix est = file_.cMf();
    return {rotationErrorDeg(truth_, est), xyErrorM(truth_, est), std::abs(truth_[2][3] - est[2][3])};
  }

  Errors visp() const {
    const CameraModel camera = loadCameraModel(camera_file_);
    std::vector<Eigen::Vector3d> object;
    for (const auto& p : report_["object_points"]) object.emplace_back(p[0], p[1], p[2]);
    std::vector<vpHomogeneousMatrix> cMo, pMf, true_poses;
    for (const auto& v : report_["views"]) {
      const vpHomogeneousMatrix FMp = matrixFrom(v["FMp"]);
      std::vector<Eigen::Vector2d> points;
      for (const auto& p : v["points_px"]) points.emplace_back(p[0], p[1]);
      const std::array<vpHomogeneousMatrix, 2> branches = parallelViewPoses(camera, object, points);
      const vpHomogeneousMatrix true_cMo = truth_ * FMp;  // the simulator's pattern is the platform frame
      vpHomogeneousMatrix M =
          rotationErrorDeg(branches[0], true_cMo) <= rotationErrorDeg(branches[1], true_cMo) ? branches[0]
                                                                                             : branches[1];
      M[2][3] = true_cMo[2][3];
      cMo.push_back(M);
      true_poses.push_back(true_cMo);
      pMf.push_back(FMp.inverse());
    }
    vpHomogeneousMatrix fMc;
    // The call as used here gives the truth from the true poses: the comparison is of the poses, not of a
    // misuse of ViSP's convention.
    EXPECT_EQ(vpHandEyeCalibration::calibrate(true_poses, pMf, fMc), 0);
    EXPECT_LT(rotationErrorDeg(truth_, fMc.inverse()), 1e-6);
    const Eigen::Vector3d dt =
        toEigen(truth_).topRightCorner<3, 1>() - toEigen(fMc.inverse()).topRightCorner<3, 1>();
    EXPECT_LT(dt.norm(), 1e-9);
    EXPECT_EQ(vpHandEyeCalibration::calibrate(cMo, pMf, fMc), 0);
    const vpHomogeneousMatrix est = fMc.inverse();
    return {rotationErrorDeg(truth_, est), xyErrorM(truth_, est), std::abs(truth_[2][3] - est[2][3])};
  }

  void expectWithinAndAtLeastAsCloseAsVisp(const std::string& what) {
    const Errors o = ours(), v = visp();
    std::printf(
        "%s: semvs rotation %.4f deg, x-y %.1f nm, z %.1f nm; ViSP rotation %.4f deg, x-y %.1f nm "
        "(z from the truth)\n",
        what.c_str(), o.rotation_deg, o.xy_m * 1e9, o.z_m * 1e9, v.rotation_deg, v.xy_m * 1e9);
    EXPECT_LT(o.rotation_deg, 0.1);
    EXPECT_LT(o.xy_m, 1e-6);
    EXPECT_LE(o.rotation_deg, v.rotation_deg);
    EXPECT_LE(o.xy_m, v.xy_m);
    EXPECT_EQ(file_.views, 12);
    EXPECT_LT(file_.rms_px, 0.5);
  }

  std::string dir_, camera_file_;
  vpHomogeneousMatrix truth_;
  nlohmann::json report_;
  StageCalibrationFile file_;
};

TEST_F(StageCalibrationRegression, DefaultCmfWithin0p1DegAnd1umAndAtLeastAsCloseAsVisp) {
  calibrate(std::nullopt);
  expectWithinAndAtLeastAsCloseAsVisp("default cMf");
}

// A cMf the simulator does not use by default (2.4 um and -1.7 um off the axis, 12 um nearer, turned by
// 1.5 to 2 deg about each axis): the recovered one is that, not the default by construction.
TEST_F(StageCalibrationRegression, NonDefaultCmfInTheSceneIsRecovered) {
  const StagePose cMf{2.4e-6, -1.7e-6, 5.0e-3 - 12e-6, 178.0, 1.5, -2.0};
  calibrate(cMf);
  const vpHomogeneousMatrix default_cMf = semFromStageBase(5.0e-3);
  ASSERT_GT(rotationErrorDeg(truth_, default_cMf), 3.0);
  expectWithinAndAtLeastAsCloseAsVisp("non-default cMf");
  EXPECT_GT(rotationErrorDeg(file_.cMf(), default_cMf), 3.0);
  // The depth comes from the autofocus (the focus curve fitted to a sweep; its std is 0.5 to 0.8 um here).
  EXPECT_LT(ours().z_m, 2e-6);
}

}  // namespace
}  // namespace semvs
