// semvs-track's command line: every bad argument is one line naming it and exit 2; an image sequence of
// known warps is tracked within the tracker's synthetic targets, a jump beyond the tracker's search is
// re-acquired by the coarse registration and a blank frame is reported lost, both said so in the CSV and
// counted in the JSON; SIGINT ends the run with no output written.
#include "cli_test_support.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include <gtest/gtest.h>
#include <visp3/core/vpPoseVector.h>
#include <visp3/core/vpRxyzVector.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <signal.h>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>
#include <vector>

namespace semvs {
namespace {

namespace fs = std::filesystem;

test::CommandResult track(const std::string& args, int timeout_s = 60) {
  return test::runCommand("timeout " + std::to_string(timeout_s) + " " + test::app("semvs-track") + " " +
                          args);
}

// The CSV as one map of column name to value per row.
std::vector<std::map<std::string, std::string>> readCsv(const std::string& path) {
  std::istringstream in(test::readFile(path));
  std::string line;
  std::vector<std::string> names;
  std::vector<std::map<std::string, std::string>> rows;
  auto split = [](const std::string& l) {
    std::vector<std::string> cells;
    std::stringstream s(l);
    for (std::string c; std::getline(s, c, ',');) cells.push_back(c);
    return cells;
  };
  if (std::getline(in, line)) names = split(line);
  while (std::getline(in, line)) {
    const std::vector<std::string> cells = split(line);
    std::map<std::string, std::string> row;
    for (size_t i = 0; i < names.size() && i < cells.size(); ++i) row[names[i]] = cells[i];
    rows.push_back(row);
  }
  return rows;
}

double num(const std::map<std::string, std::string>& row, const std::string& name) {
  const auto it = row.find(name);
  return it == row.end() ? NAN : std::stod(it->second);
}

TEST(TrackCli, EveryBadArgumentIsOneLineNamingItAndExit2) {
  const std::string dir = test::scratchDirectory("TrackCliBad");
  const std::string scene = test::sceneCopy(dir);
  const std::string out = " --output " + dir + "/t.csv";
  cv::imwrite(dir + "/one_0000.png", cv::Mat(64, 64, CV_8U, cv::Scalar(128)));
  test::writeFile(dir + "/curve.csv", "working_distance_m,sharpness\n");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--scene " + scene + " --dof 5" + out, "--dof '5': expected 4 or 6"},
      {"--scene " + scene + " --dof 8e-6" + out, "--depth-of-field"},
      {"--images '" + dir + "/one_%04d.png' --dof 6" + out, "--init-pose"},
      {"--scene " + scene + " --init-pose " + dir + "/curve.csv" + out, "--init-pose: only with --dof 6"},
      {"--scene " + scene + " --dof 6 --no-blur" + out, "--no-blur"},
      {"--scene " + scene + " --plots ''" + out, "--plots"},
      {"--images '" + dir + "/none_*.png'" + out, "found 0 regular files"},
      {out, "--scene, --devices with --device-config, or --images"},
      {"--scene " + scene + " --images '" + dir + "/f_%04d.png'" + out, "--images"},
      {"--images '" + dir + "/f.png'" + out, "--images"},
      {"--images '" + dir + "/f_%d_%d.png'" + out, "--images"},
      {"--images '" + dir + "/one_%04d.png'" + out, "at least two frames"},
      {"--images '" + dir + "/f_%04d.png' --motion none" + out, "--motion"},
      {"--scene " + scene + " --template 1,2,3" + out, "--template"},
      {"--scene " + scene + " --template 0,0,100,100" + out, "--template"},
      {"--scene " + scene + " --template 100,100,4,4" + out, "--template"},
      {"--scene " + scene + " --frames 0" + out, "--frames"},
      {"--scene " + scene + " --frames 100001" + out, "--frames"},
      {"--scene " + scene + " --focus-curve " + dir + "/curve.csv" + out, "--focus-curve"},
      {"--images '" + dir + "/one_%04d.png' --depth" + out, "--focus-curve"},
      {"--scene " + scene + " --motion bad" + out, "--motion"},
      {"--scene " + scene + " --motion sine:axis=x,max_speed=0.5,period=1" + out, "--motion"},
      {"--scene " + scene + " --motion ramp:axis=rz,speed=5 --frames 25" + out,
       "to 31.5 deg within 5.5 s, beyond the stage's range [-15, 15]"},
      {"--scene " + scene + " --plot " + dir + "/t.svg" + out, "--plot"},
      {"--scene " + scene + " --output " + scene, "--log '" + scene + "' is the input --scene"},
      {"--scene " + scene + " --log " + dir, "is a directory"},
      {"--scene " + scene + " --json " + dir + "/t.csv" + out, "--json"},
      {"--scene " + scene + " --camera " + dir + "/missing.yaml" + out, "--camera"},
      {"--scene " + scene + " --frame-period 2" + out, "--frame-period"},
      {"--scene " + scene + " --depth --depth-of-field nan" + out, "--depth-of-field"},
      {"--scene " + dir + "/missing.yaml" + out, "--scene"},
      {"--devices " + dir + "/missing.so --device-config " + scene + out, "--devices"},
      {"--scene " + scene + " --bogus" + out, "--bogus"},
  };
  for (const auto& [args, named] : cases) {
    test::expectOneLine(track(args), 2, named, args);
    EXPECT_FALSE(fs::exists(dir + "/t.csv")) << args;
  }
}

// --dof (4 or 6) and --depth together, and --depth-of-field taken (it was read from --dof's count: the
// focus sweep then had a depth of field of 0 and every sample at one working distance).
TEST(TrackCli, DepthWithDofAndADepthOfFieldRunsTheSweepWithThatDepthOfField) {
  const std::string dir = test::scratchDirectory("TrackCliDepthDof");
  const std::string scene = test::sceneCopy(dir);
  const test::CommandResult r = track(
      "--scene " + scene + " --dof 4 --depth --depth-of-field 20e-6 --frames 2 --json " + dir + "/t.json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(test::readFile(dir + "/t.json"));
  EXPECT_DOUBLE_EQ(j["depth_of_field_m"].get<double>(), 20e-6);
  EXPECT_DOUBLE_EQ(j["wobble_m"].get<double>(), 5e-6);
}

// A ViSP .pos that is not six finite numbers: exit 1 (the file's content), one line naming the file.
TEST(TrackCli, InitialPoseFileThatIsNotSixFiniteNumbersIsOneLineNamingIt) {
  const std::string dir = test::scratchDirectory("TrackCliInitPose");
  const std::string scene = test::sceneCopy(dir);
  for (const auto& [content, named] :
       std::vector<std::pair<std::string, std::string>>{{"0 0 5e-3 0.1 0\n", "found 5"},
                                                        {"0 0 5e-3 0.1 0 0 7\n", "found more: '7'"},
                                                        {"0 0 5e-3 nan 0 0\n", "got 'nan'"},
                                                        {"0 0 5e-3 0.1x 0 0\n", "got '0.1x'"}}) {
    test::writeFile(dir + "/c.pos", content);
    const std::string args =
        "--scene " + scene + " --dof 6 --init-pose " + dir + "/c.pos --frames 1 --log " + dir + "/t.csv";
    const test::CommandResult r = track(args);
    test::expectOneLine(r, 1, dir + "/c.pos: expected six", args);
    EXPECT_NE(r.err.find(named), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir + "/t.csv"));
  }
}

// Frame k of the sequence: the base image with its template point x (relative to the template centre c0)
// moved to R(theta) x + c0 + t, i.e. exactly the tracker's warp (theta, tx, ty).
cv::Mat warped(const cv::Mat& base, const cv::Point2d& c0, double theta, double tx, double ty) {
  const double c = std::cos(theta), s = std::sin(theta);
  const cv::Matx23d M(c, -s, c0.x + tx - (c * c0.x - s * c0.y), s, c, c0.y + ty - (s * c0.x + c * c0.y));
  cv::Mat out;
  cv::warpAffine(base, out, M, base.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

TEST(TrackCli, ImageSequenceOfKnownWarpsIsTrackedAJumpReacquiredAndABlankFrameLost) {
  const std::string dir = test::scratchDirectory("TrackCliSequence");
  const cv::Mat gold = cv::imread(test::dataPath("textures/gold.png"), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gold.empty());
  cv::Mat base;
  cv::GaussianBlur(gold(cv::Rect(600, 700, 640, 480)), base, cv::Size(), 1.0);
  const cv::Rect rect(192, 112, 256, 256);
  const cv::Point2d c0(rect.x + 0.5 * (rect.width - 1), rect.y + 0.5 * (rect.height - 1));
  struct Truth {
    double theta_deg, tx, ty;
  };
  // Small steps, then a jump of 70 px and 6 deg (beyond the tracker's 48 px search margin), then a blank
  // frame (beam blanked), then small steps again.
  std::vector<Truth> truth = {{0, 0, 0},        {0.3, 0.6, -0.4},  {0.6, 1.3, -0.9},
                              {0.9, 1.9, -1.2}, {6.9, 71.9, 20.8}, {7.1, 72.5, 21.1},
                              {0, 0, 0},        {7.4, 73.0, 21.5}, {7.6, 73.4, 21.9}};
  const int blank = 6;
  for (size_t k = 0; k < truth.size(); ++k) {
    char name[64];
    std::snprintf(name, sizeof name, "/frame_%04zu.png", k);
    const cv::Mat frame = static_cast<int>(k) == blank
                              ? cv::Mat(base.size(), CV_8U, cv::Scalar(90))
                              : warped(base, c0, truth[k].theta_deg * M_PI / 180, truth[k].tx, truth[k].ty);
    ASSERT_TRUE(cv::imwrite(dir + name, frame));
  }
  const std::string args = "--images '" + dir + "/frame_%04d.png' --template 192,112,256,256 --output " +
                           dir + "/t.csv --json " + dir + "/t.json --plot " + dir + "/t.png";
  const test::CommandResult r = track(args);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto rows = readCsv(dir + "/t.csv");
  ASSERT_EQ(rows.size(), truth.size());
  for (size_t k = 1; k < rows.size(); ++k) {
    const auto& row = rows[k];
    std::printf("frame %zu: %s lost %s reacquired %s, theta %.4f tx %.4f ty %.4f\n", k,
                row.at("status").c_str(), row.at("lost").c_str(), row.at("reacquired").c_str(),
                num(row, "theta_deg"), num(row, "tx_px"), num(row, "ty_px"));
    if (static_cast<int>(k) == blank) {
      EXPECT_EQ(row.at("lost"), "1");
      EXPECT_EQ(row.at("status"), "no texture");
      EXPECT_EQ(row.at("reacquired"), "0");
      continue;
    }
    EXPECT_EQ(row.at("lost"), "0") << "frame " << k;
    EXPECT_EQ(row.at("reacquired"), k == 4 ? "1" : "0") << "frame " << k;
    // The tracker's synthetic targets (docs/tracking.md): 0.01 deg, 0.05 px.
    EXPECT_NEAR(num(row, "theta_deg"), truth[k].theta_deg, 0.01) << "frame " << k;
    EXPECT_NEAR(num(row, "tx_px"), truth[k].tx, 0.05) << "frame " << k;
    EXPECT_NEAR(num(row, "ty_px"), truth[k].ty, 0.05) << "frame " << k;
    // No camera: no metric pose, the angle all the same.
    EXPECT_TRUE(std::isnan(num(row, "x_m")));
    EXPECT_NEAR(num(row, "rz_deg"), num(row, "theta_deg"), 1e-6);
  }
  const nlohmann::json j = nlohmann::json::parse(test::readFile(dir + "/t.json"));
  EXPECT_EQ(j["frames"], 8);
  EXPECT_EQ(j["frames_tracked"], 7);
  EXPECT_EQ(j["lost_frames"], nlohmann::json::array({blank}));
  EXPECT_EQ(j["reacquisitions"], 1);
  EXPECT_EQ(j["stop_reason"], "finished");
  EXPECT_TRUE(fs::exists(dir + "/t.png"));
  // The same frames as a glob, read in name order: the same track.
  const test::CommandResult g =
      track("--images '" + dir + "/frame_*.png' --template 192,112,256,256 --log " + dir + "/g.csv");
  ASSERT_EQ(g.exit_code, 0) << g.err;
  const auto glob_rows = readCsv(dir + "/g.csv");
  ASSERT_EQ(glob_rows.size(), rows.size());
  for (size_t k = 0; k < rows.size(); ++k)
    for (const char* column : {"tx_px", "ty_px", "theta_deg", "sigma_px", "status"})
      EXPECT_EQ(glob_rows[k].at(column), rows[k].at(column)) << "frame " << k << " " << column;
}

// --dof 6 as a lab runs it on its own images: a glob of noise-free renders of the 5-deg tilted sample moved
// and turned about each axis, the camera from a calib.yaml and the first pose from a ViSP .pos. Each
// frame's pose relative to the first, from the CSV, against the moves rendered (the library's
// noise-free bounds: planar_pose_tracker_test).
TEST(TrackCli, SixDofOnAnImageSequenceWithACalibrationAndAnInitialPoseRecoversTheMoves) {
  const std::string dir = test::scratchDirectory("TrackCliSixDofImages");
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  scene.sem.noise_scale = 0;
  scene.stage.initial_pose = scene.stage.desired_pose;  // tilted 5 deg about x
  Simulation sim = makeSimulation(scene);
  const vpHomogeneousMatrix cMs0 = sim.sampleInSem(0);
  struct Move {
    double dx, dy, rx, ry, rz;  // m, deg: the sample in the SEM frame, turned about its origin
  };
  const std::vector<Move> moves = {{0, 0, 0, 0, 0},
                                   {0.4e-6, -0.2e-6, 0, 0, 0.2},
                                   {0.8e-6, -0.3e-6, 0.15, 0, 0.4},
                                   {1.1e-6, -0.5e-6, 0.25, -0.2, 0.5}};
  for (size_t k = 0; k < moves.size(); ++k) {
    const Move& m = moves[k];
    vpHomogeneousMatrix M = cMs0;
    M.insert(vpRotationMatrix(vpRxyzVector(m.rx * M_PI / 180, m.ry * M_PI / 180, m.rz * M_PI / 180)) *
             cMs0.getRotationMatrix());
    M[0][3] += m.dx, M[1][3] += m.dy;
    cv::Mat f, u8;
    sim.sem->renderNoiseFree(M, &f);
    f.convertTo(u8, CV_8U);
    ASSERT_TRUE(cv::imwrite(dir + "/f_" + std::to_string(k) + ".png", u8));
  }
  const CameraModel cam = sim.sem->parallelCamera();
  test::writeCalibration(dir + "/calib.yaml", CameraModelKind::kParallel, cam.width, cam.height, cam.px,
                         cam.py);
  const vpPoseVector p0(cMs0);
  test::writeFile(dir + "/c.pos", [&] {
    std::ostringstream os;
    os.precision(17);
    for (int i = 0; i < 6; ++i) os << p0[i] << "\n";
    return os.str();
  }());
  const test::CommandResult r = track("--images '" + dir + "/f_*.png' --dof 6 --camera " + dir +
                                      "/calib.yaml --init-pose " + dir + "/c.pos --log " + dir + "/t.csv");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto rows = readCsv(dir + "/t.csv");
  ASSERT_EQ(rows.size(), moves.size());
  for (size_t k = 1; k < rows.size(); ++k) {
    EXPECT_EQ(rows[k].at("lost"), "0") << "frame " << k;
    EXPECT_EQ(rows[k].at("tilts_held"), "0") << "frame " << k;
    EXPECT_NEAR(num(rows[k], "x_m"), moves[k].dx, 1e-9) << "frame " << k;
    EXPECT_NEAR(num(rows[k], "y_m"), moves[k].dy, 1e-9) << "frame " << k;
    EXPECT_NEAR(num(rows[k], "rx_deg"), moves[k].rx, 0.02) << "frame " << k;
    EXPECT_NEAR(num(rows[k], "ry_deg"), moves[k].ry, 0.02) << "frame " << k;
    EXPECT_NEAR(num(rows[k], "rz_deg"), moves[k].rz, 0.0005) << "frame " << k;
  }
}

// A device plugin (the simulated pair behind the plugin interface): no ground truth columns, the pose from
// the microscope's pixel size; the sample at rest stays where it was.
TEST(TrackCli, DevicePluginRunHasThePoseFromTheMicroscopeAndNoTruth) {
  const std::string dir = test::scratchDirectory("TrackCliDevices");
  test::writeFile(dir + "/devices.yaml", "scene: " + test::sceneCopy(dir) + "\n");
  const std::string plugin =
      std::string(SEMVS_BINARY_DIR) + "/tests/devices/plugins/semvs_test_sim_devices.so";
  const test::CommandResult r =
      track("--devices " + plugin + " --device-config " + dir + "/devices.yaml --frames 4 --output " + dir +
            "/t.csv --json " + dir + "/t.json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto rows = readCsv(dir + "/t.csv");
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[0].count("true_x_m"), 0u);
  for (size_t k = 1; k < rows.size(); ++k) {
    EXPECT_EQ(rows[k].at("lost"), "0");
    EXPECT_TRUE(std::isfinite(num(rows[k], "x_m")));
    // At rest: within 5 of the tracker's predicted std of the zero motion.
    EXPECT_LE(std::abs(num(rows[k], "tx_px")), 5 * num(rows[k], "tx_std_px")) << "frame " << k;
    EXPECT_LE(std::abs(num(rows[k], "ty_px")), 5 * num(rows[k], "ty_std_px")) << "frame " << k;
  }
  EXPECT_EQ(nlohmann::json::parse(test::readFile(dir + "/t.json"))["source"], "devices");
}

// No output and no temporary left in `dir` by an interrupted run.
void expectNothingWritten(const std::string& dir) {
  EXPECT_FALSE(fs::exists(dir + "/t.csv"));
  EXPECT_FALSE(fs::exists(dir + "/t.json"));
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
}

// As under `timeout -s INT`: SIGINT to the tool, then to its process group, so the tool takes it twice. The
// copy was taken for an operator's second signal, which ends the process at once: exit 130 without the line.
// The signal goes after the first frame's progress line, once the handlers exist (before cli::run installs
// them SIGINT's default action ends the tool, with no line).
TEST(TrackCli, SigintStopsTheRunWithNoOutputWritten) {
  const std::string dir = test::scratchDirectory("TrackCliSigint");
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r = test::runAndSignalAsTimeout(
      dir,
      {test::app("semvs-track"), "--scene", scene, "--motion", "sine:axis=x,max_speed=2e-6,period=20",
       "--frames", "100000", "--output", dir + "/t.csv", "--json", dir + "/t.json"},
      "semvs-track: 1 of 100000 (frame)", SIGINT);
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 130) << r.err;
  EXPECT_EQ(
      test::lastLine(r.err).rfind("semvs-track: interrupted by SIGINT: tracking: stopped by request", 0), 0u)
      << r.err;
  EXPECT_NE(r.err.find("no outputs written"), std::string::npos) << r.err;
  expectNothingWritten(dir);
}

// In the start-up's focus sweep (--depth), before the first tracked frame: the same line, "during the focus
// sweep".
TEST(TrackCli, SigintInTheFocusSweepStopsTheRunWithNoOutputWritten) {
  const std::string dir = test::scratchDirectory("TrackCliSigintSweep");
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r =
      test::runAndSignalAsTimeout(dir,
                                  {test::app("semvs-track"), "--scene", scene, "--depth", "--frames",
                                   "100000", "--output", dir + "/t.csv", "--json", dir + "/t.json"},
                                  "semvs-track: 1 of 33 (focus sweep)", SIGINT);
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 130) << r.err;
  EXPECT_EQ(test::lastLine(r.err),
            "semvs-track: interrupted by SIGINT: during the focus sweep; no outputs written")
      << r.err;
  expectNothingWritten(dir);
}

}  // namespace
}  // namespace semvs
