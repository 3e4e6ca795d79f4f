// calibrateStage on synthetic parallel views (no renderer): a non-default cMf recovered from exact and from
// noisy corners, the depth gauge, the refusals; stage.yaml and beam.yaml written and read back, and every bad
// value refused with one line naming the file and the key.
#include "semvs/calibration/stage_calibration.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <random>

namespace semvs {
namespace {

double translationError(const vpHomogeneousMatrix& a, const vpHomogeneousMatrix& b) {
  return (toEigen(a).topRightCorner<3, 1>() - toEigen(b).topRightCorner<3, 1>()).norm();
}

double rotationErrorDeg(const vpHomogeneousMatrix& a, const vpHomogeneousMatrix& b) {
  const Eigen::Matrix3d R = toEigen(a).topLeftCorner<3, 3>().transpose() * toEigen(b).topLeftCorner<3, 3>();
  return rad2deg(Eigen::AngleAxisd(R).angle());
}

// Views of a 9 x 7 grid of 5 um on a platform moved through the tool's pose plan (about the platform origin),
// projected by a 1000x parallel camera, with Gaussian noise of `noise_px`.
StageCalibrationProblem syntheticProblem(const vpHomogeneousMatrix& cMf, const vpHomogeneousMatrix& pMo,
                                         double noise_px, bool with_translations = true) {
  StageCalibrationProblem p;
  p.camera.px = p.camera.py = 8.97e6;
  p.camera.u0 = 511.5, p.camera.v0 = 383.5, p.camera.width = 1024, p.camera.height = 768;
  for (int r = 0; r < 7; ++r)
    for (int c = 0; c < 9; ++c) p.object_points.emplace_back((c - 4) * 5e-6, (3 - r) * 5e-6, 0.0);
  const double t = 20e-6, a = 3;
  std::vector<StagePose> poses = {{0, 0, 0, 0, 0, 0},  {0, 0, 0, a, 0, 0}, {0, 0, 0, 0, a, 0},
                                  {0, 0, 0, 0, 0, a},  {t, 0, 0, a, 0, 0}, {0, t, 0, -a, a, 0},
                                  {-t, t, 0, 0, -a, a}};
  if (with_translations)
    poses.insert(poses.begin() + 1, {{t, 0, 0, 0, 0, 0}, {0, t, 0, 0, 0, 0}, {0, 0, t, 0, 0, 0}});
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0, noise_px);
  for (const StagePose& q : poses) {
    StageCalibrationView v;
    v.FMp = toHomogeneous(q);
    const Eigen::Matrix4d cMo = toEigen(cMf * v.FMp * pMo);
    for (const auto& X : p.object_points) {
      const Eigen::Vector3d cX = cMo.topLeftCorner<3, 3>() * X + cMo.topRightCorner<3, 1>();
      const double ey = n(rng);  // y first, as GCC ordered the arguments when the figures were made
      const double ex = n(rng);
      v.points.push_back(p.camera.project(cX) + Eigen::Vector2d(ex, ey));
    }
    p.views.push_back(v);
  }
  // The depth of the plane on the axis in view 0, as an autofocus would find it.
  const Eigen::Matrix4d c0 = toEigen(cMf * p.views[0].FMp * pMo);
  const Eigen::Vector3d normal = c0.block<3, 1>(0, 2);
  p.reference_depth = normal.dot(c0.block<3, 1>(0, 3)) / normal.z();
  p.reference_depth_std = 0.5e-6;
  return p;
}

const vpHomogeneousMatrix kCmf = toHomogeneous({3e-6, -2e-6, 5.01e-3, 177.5, 1.2, -2.5});
const vpHomogeneousMatrix kPmo = toHomogeneous({1.5e-6, -0.5e-6, 2e-6, 0.4, -0.3, 12});

TEST(StageCalibration, ExactViewsGiveANonDefaultCmfAndPmoToRoundOff) {
  const StageCalibrationResult r = calibrateStage(syntheticProblem(kCmf, kPmo, 0.0));
  EXPECT_LT(rotationErrorDeg(r.cMf, kCmf), 1e-7);
  EXPECT_LT(translationError(r.cMf, kCmf), 1e-11);
  EXPECT_LT(rotationErrorDeg(r.pMo, kPmo), 1e-6);
  EXPECT_LT(r.rms_px, 1e-6);
  EXPECT_EQ(r.views, 10);
  EXPECT_EQ(r.translation_views, 3);
}

TEST(StageCalibration, NoisyViewsWithinTheirStd) {
  const StageCalibrationResult r = calibrateStage(syntheticProblem(kCmf, kPmo, 0.1));
  const StagePose e = toStagePose(r.cMf), t = toStagePose(kCmf);
  const std::array<double, 6> d = {e.x - t.x,           e.y - t.y,           e.z - t.z,
                                   e.rx_deg - t.rx_deg, e.ry_deg - t.ry_deg, e.rz_deg - t.rz_deg};
  for (int i = 0; i < 6; ++i) {
    if (i == 2) continue;  // the depth is the measurement's (exact here)
    EXPECT_GT(r.cMf_std[i], 0) << i;
    EXPECT_LT(std::abs(d[i]), 4 * r.cMf_std[i]) << i << ": " << d[i] << " std " << r.cMf_std[i];
  }
  EXPECT_LT(rotationErrorDeg(r.cMf, kCmf), 0.05);
  EXPECT_NEAR(r.rms_px, 0.1 * std::sqrt(2.0), 0.01);  // per point: two coordinates of 0.1 px each
  EXPECT_EQ(r.cMf_std[2], 0.5e-6);
}

TEST(StageCalibration, TheDepthGaugeMovesCmfAlongTheAxisOnly) {
  StageCalibrationProblem p = syntheticProblem(kCmf, kPmo, 0.0);
  p.reference_depth += 7e-6;
  const StageCalibrationResult r = calibrateStage(p);
  const Eigen::Vector3d d = toEigen(r.cMf).topRightCorner<3, 1>() - toEigen(kCmf).topRightCorner<3, 1>();
  EXPECT_NEAR(d.z(), 7e-6, 1e-11);
  EXPECT_LT(d.head<2>().norm(), 1e-11);
}

TEST(StageCalibration, WithoutThreePureTranslationsItIsRefused) {
  const std::string e = test::errorOf([] { calibrateStage(syntheticProblem(kCmf, kPmo, 0.0, false)); });
  EXPECT_NE(e.find("pure translations along 3 independent directions"), std::string::npos) << e;
}

TEST(StageCalibration, APerspectiveCameraOrAMissingPointIsRefused) {
  StageCalibrationProblem p = syntheticProblem(kCmf, kPmo, 0.0);
  p.views[2].points.pop_back();
  EXPECT_NE(test::errorOf([&] { calibrateStage(p); }).find("view 2 has 62 points, expected 63"),
            std::string::npos);
  p = syntheticProblem(kCmf, kPmo, 0.0);
  p.camera.kind = CameraModelKind::kPerspective;
  EXPECT_NE(test::errorOf([&] { calibrateStage(p); }).find("parallel model"), std::string::npos);
}

TEST(StageCalibrationFile, WrittenAndReadBack) {
  const std::string dir = test::scratchDirectory("StageCalibrationFile");
  StageCalibrationFile f;
  f.sem_from_stage_base = toStagePose(kCmf);
  f.sem_from_stage_base_std = {1e-8, 2e-8, 3e-7, 0.004, 0.005, 0.003};
  f.views = 12, f.rms_px = 0.18, f.depth_source = "autofocus";
  saveStageCalibration(f, dir + "/stage.yaml");
  const StageCalibrationFile g = loadStageCalibration(dir + "/stage.yaml");
  EXPECT_EQ(g.sem_from_stage_base.toArray(), f.sem_from_stage_base.toArray());
  EXPECT_EQ(g.sem_from_stage_base_std, f.sem_from_stage_base_std);
  EXPECT_EQ(g.views, 12);
  EXPECT_EQ(g.rms_px, 0.18);
  EXPECT_EQ(g.depth_source, "autofocus");
  EXPECT_LT(rotationErrorDeg(g.cMf(), kCmf), 1e-9);

  BeamFile b;
  b.alpha_rad = 3e-3, b.alpha_std_rad = 3e-5, b.probe_diameter_m = 1.1e-8, b.probe_diameter_std_m = 1.1e-8;
  b.working_distance_m = 5e-3;
  saveBeamModel(b, dir + "/beam.yaml");
  const BeamFile c = loadBeamModel(dir + "/beam.yaml");
  EXPECT_EQ(c.alpha_rad, b.alpha_rad);
  EXPECT_EQ(c.alpha_std_rad, b.alpha_std_rad);
  EXPECT_EQ(c.probe_diameter_m, b.probe_diameter_m);
  EXPECT_EQ(c.working_distance_m, b.working_distance_m);
}

// Each bad value: one line naming the file and the key.
TEST(StageCalibrationFile, BadValuesAreOneLineNamingTheFileAndTheKey) {
  const std::string dir = test::scratchDirectory("StageCalibrationFile");
  const std::string good_std = "sem_from_stage_base_std: [0, 0, 0, 0, 0, 0]\nviews: 3\nrms_px: 0.1\n";
  const std::vector<std::pair<std::string, std::string>> stage_cases = {
      {"sem_from_stage_base: [0, 0, .nan, 180, 0, 0]\n" + good_std,
       "key sem_from_stage_base[z] is not finite"},
      {"sem_from_stage_base: [0, 0, .inf, 180, 0, 0]\n" + good_std,
       "key sem_from_stage_base[z] is not finite"},
      {"sem_from_stage_base: [0, 0, 0.005, 181, 0, 0]\n" + good_std, "key sem_from_stage_base[rx] is 181"},
      {"sem_from_stage_base: [0.5, 0, 0.005, 180, 0, 0]\n" + good_std, "key sem_from_stage_base[x] is 0.5"},
      {"sem_from_stage_base: [0, 0, 0, 180, 0, 0]\n" + good_std, "key sem_from_stage_base[z] is 0"},
      {"sem_from_stage_base: [0, 0, 0.005, 180, 0]\n" + good_std, "key sem_from_stage_base must be [x, y, z"},
      {"sem_from_stage_base: [0, 0, 0.005, 180, 0, 0]\nsem_from_stage_base_std: [0, 0, 0, -1, 0, 0]\nviews: "
       "3\n"
       "rms_px: 0.1\n",
       "key sem_from_stage_base_std[rx] is -1"},
      {"sem_from_stage_base: [0, 0, 0.005, 180, 0, 0]\nsem_from_stage_base_std: [0, 0, 0, 0, 0, 0]\nviews: "
       "2.5\n"
       "rms_px: 0.1\n",
       "key views must be a whole number"},
      {"sem_from_stage_base: [0, 0, 0.005, 180, 0, 0]\n" + good_std + "extra: 1\n", "unknown key extra"},
      {good_std, "missing key sem_from_stage_base"},
      // A control byte and bytes of another encoding (a fuzzer's finding: they did not come back the same).
      {"sem_from_stage_base: [0, 0, 0.005, 180, 0, 0]\n" + good_std +
           "depth_source: \"auto\\x1a\\x8bfocus\"\n",
       "key depth_source must be printable ASCII text"},
  };
  int i = 0;
  for (const auto& [text, expected] : stage_cases) {
    const std::string path = dir + "/stage" + std::to_string(i++) + ".yaml";
    test::writeFile(path, text);
    const std::string e = test::errorOf([&] { loadStageCalibration(path); });
    EXPECT_NE(e.find(path + ": " + expected), std::string::npos)
        << "expected: " << expected << "\ngot: " << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
  const std::string beam_rest =
      "alpha_std_rad: 0\nprobe_diameter_m: 1e-8\nprobe_diameter_std_m: 0\n"
      "working_distance_m: 0.005\n";
  const std::vector<std::pair<std::string, std::string>> beam_cases = {
      {"alpha_rad: .nan\n" + beam_rest, "key alpha_rad is not finite"},
      {"alpha_rad: 0\n" + beam_rest, "key alpha_rad is 0"},
      {"alpha_rad: 0.2\n" + beam_rest, "key alpha_rad is 0.2"},
      {"alpha_rad: abc\n" + beam_rest, "key alpha_rad is not a number"},
      {beam_rest, "missing key alpha_rad"},
  };
  for (const auto& [text, expected] : beam_cases) {
    const std::string path = dir + "/beam" + std::to_string(i++) + ".yaml";
    test::writeFile(path, text);
    const std::string e = test::errorOf([&] { loadBeamModel(path); });
    EXPECT_NE(e.find(path + ": " + expected), std::string::npos)
        << "expected: " << expected << "\ngot: " << e;
  }
}

// yaml-cpp's own message can hold the offending bytes raw: for a control character and a NUL in a key it ends
// in "unknown escape character: " and a newline (a fuzzer's finding).
TEST(StageCalibrationFile, AParserMessageHoldingANewlineStaysOneLine) {
  const std::string path = test::scratchDirectory("StageCalibrationFileParser") + "/stage.yaml";
  test::writeFile(path, std::string("views: 3\nalp\x01\0\nrms_px: 0.1\n", 27));
  const std::string e = test::errorOf([&] { loadStageCalibration(path); });
  EXPECT_EQ(e.rfind(path + ": not valid YAML (line 3, column ", 0), 0u) << e;
  EXPECT_EQ(e.find_first_of("\n\r"), std::string::npos) << e;
}

}  // namespace
}  // namespace semvs
