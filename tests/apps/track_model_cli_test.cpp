// semvs-track-model as a user meets it: usage errors exit 2 with one line naming the argument; a bad views
// file names the file and the key and writes nothing; --simulate tracks a known trajectory and writes the
// poses, their std and the summary; --images tracks sequences read from disk.
#include "semvs/core/pose.hpp"
#include "semvs/devices/sim/scan_noise.hpp"
#include "semvs/tracking/model_render.hpp"
#include "semvs/tracking/views_file.hpp"

#include "test_support.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <sstream>

namespace semvs {
namespace {

namespace fs = std::filesystem;

const std::string kPose = "0,0,0,4,-3,20";

std::string baseArgs() {
  return "--model " + test::dataPath("tracking/box_part.cao") + " --views " +
         test::dataPath("tracking/two_sem_views.yaml") + " --initial-pose " + kPose;
}

std::vector<std::vector<std::string>> readCsv(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(test::readFile(path));
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> cells;
    std::istringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) cells.push_back(cell);
    rows.push_back(cells);
  }
  return rows;
}

TEST(TrackModelCli, UsageErrorsExitTwoWithOneLineNamingTheArgument) {
  const std::string exe = test::app("semvs-track-model");
  const std::string dir = test::scratchDirectory("track_model_cli");
  const std::string out = " --output " + dir + "/p.csv";
  struct Case {
    std::string args, must_contain;
  } cases[] = {
      {"", "--model"},
      {baseArgs() + out, "one of --images or --simulate"},
      {"--model " + test::dataPath("tracking/box_part.cao") + " --views " +
           test::dataPath("tracking/two_sem_views.yaml") + " --initial-pose 0,0,0,4,-3 --simulate" + out,
       "--initial-pose"},
      {"--model " + test::dataPath("tracking/box_part.cao") + " --views " +
           test::dataPath("tracking/two_sem_views.yaml") + " --initial-pose 0,0,nan,4,-3,20 --simulate" + out,
       "--initial-pose"},
      {baseArgs() + " --simulate --frames 0" + out, "--frames"},
      {baseArgs() + " --simulate --scan-speed 9" + out, "--scan-speed"},
      {baseArgs() + " --motion 1,2,3,4,5,6" + out, "--motion"},
      {baseArgs() + " --images 'left=" + dir + "/a.png'" + out, "--images"},
      {baseArgs() + " --images 'left=" + dir + "/a_%s.png'" + out, "--images"},
      {baseArgs() + " --images 'top=" + dir + "/a_%04d.png' --images 'right=" + dir + "/b_%04d.png'" + out,
       "no view named 'top'"},
      {baseArgs() + " --images 'left=" + dir + "/a_%04d.png'" + out, "expected a sequence for view 'right'"},
      {baseArgs() + " --images 'left=" + dir + "/a_%04d.png' --images 'right=" + dir + "/b_%04d.png'" + out,
       "no frame 0"},
      {baseArgs() + " --images 'left=x%d' --simulate" + out, "--images"},
      {baseArgs() + " --simulate --output " + test::dataPath("tracking/box_part.cao"), "--output"},
      {baseArgs() + " --simulate" + out + " --plot " + dir + "/p.svg", "--plot"},
  };
  for (const auto& c : cases) {
    const test::CommandResult r = test::runCommand(exe + " " + c.args);
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.err;
    EXPECT_EQ(test::lineCount(r.err), 1) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.must_contain), std::string::npos) << c.args << "\n" << r.err;
  }
  EXPECT_FALSE(fs::exists(dir + "/p.csv"));
}

TEST(TrackModelCli, BadViewsFileNamesTheFileAndKeyAndWritesNothing) {
  const std::string dir = test::scratchDirectory("track_model_cli");
  std::string views = test::readFile(test::dataPath("tracking/two_sem_views.yaml"));
  views.replace(views.find("px: 1.5e5"), 9, "px: .nan");
  test::writeFile(dir + "/views.yaml", views);
  const test::CommandResult r = test::runCommand(
      test::app("semvs-track-model") + " --model " + test::dataPath("tracking/box_part.cao") + " --views " +
      dir + "/views.yaml --initial-pose " + kPose + " --simulate --frames 2 --output " + dir +
      "/p.csv --json " + dir + "/s.json");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_EQ(test::lineCount(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(dir + "/views.yaml: cameras[0].px: expected a positive number"), std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(dir + "/p.csv"));
  EXPECT_FALSE(fs::exists(dir + "/s.json"));
}

TEST(TrackModelCli, SimulateTracksTheKnownTrajectoryAndWritesPosesStdAndSummary) {
  const std::string dir = test::scratchDirectory("track_model_cli");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-track-model") + " " + baseArgs() +
                       " --simulate --motion 100e-6,0,0,0,0,5 --frames 6 --output " + dir + "/p.csv --json " +
                       dir + "/s.json --plot " + dir + "/p.png");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("semvs-track-model: 6 of 6"), std::string::npos) << r.err;  // progress on stderr
  const auto rows = readCsv(dir + "/p.csv");
  ASSERT_EQ(rows.size(), 7u);
  EXPECT_EQ(rows[0][0], "frame");
  EXPECT_EQ(rows[0][8], "std_tx_m");
  EXPECT_EQ(rows[0][21], "control_points");
  EXPECT_EQ(rows[0][23], "true_x_m");
  for (std::size_t i = 1; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].size(), rows[0].size());
    EXPECT_EQ(rows[i][1], "ok") << i;
    // The pose follows the truth within a few um and a few tenths of a degree; its std is below a um.
    EXPECT_NEAR(std::stod(rows[i][2]), std::stod(rows[i][23]), 3e-6) << i;
    EXPECT_NEAR(std::stod(rows[i][7]), std::stod(rows[i][28]), 0.5) << i;
    EXPECT_GT(std::stod(rows[i][8]), 0);
    EXPECT_LT(std::stod(rows[i][8]), 1e-6);
    EXPECT_GT(std::stoi(rows[i][21]), 100);
  }
  EXPECT_NEAR(std::stod(rows[6][23]), 100e-6, 1e-12);  // the end of the motion
  EXPECT_NEAR(std::stod(rows[6][28]), 25, 1e-9);
  const nlohmann::json s = nlohmann::json::parse(test::readFile(dir + "/s.json"));
  EXPECT_EQ(s["frames"], 6);
  EXPECT_EQ(s["tracked"], 6);
  EXPECT_GT(s["mean_predicted_std"]["tx_m"].get<double>(), 0);
  EXPECT_TRUE(s.contains("measured_error_std"));
  EXPECT_FALSE(cv::imread(dir + "/p.png").empty());
}

// Images written by the SEM part renderer and the scan noise, read back as two sequences.
TEST(TrackModelCli, ImagesTracksSequencesReadFromDisk) {
  const std::string dir = test::scratchDirectory("track_model_cli");
  const ViewsFile views = loadViewsFile(test::dataPath("tracking/two_sem_views.yaml"));
  const auto cams = views.trackingCameras();
  const CaoModel model = loadCaoModel(test::dataPath("tracking/box_part.cao"));
  const char* names[2] = {"a", "b"};
  for (std::size_t v = 0; v < 2; ++v) {
    SemScanNoise noise(3, 40 + v);
    for (int i = 0; i < 3; ++i) {
      const vpHomogeneousMatrix wMo = toHomogeneous(StagePose{20e-6 * i, 0, 0, 4, -3, 20});
      SemRenderOptions o;
      o.focus_depth_m = (cams[v].cMw * wMo)[2][3];
      char file[64];
      std::snprintf(file, sizeof file, "/%s_%03d.png", names[v], i);
      cv::imwrite(dir + file, noise.apply(renderModelSem(model, cams[v], wMo, o)));
    }
  }
  const test::CommandResult r =
      test::runCommand(test::app("semvs-track-model") + " " + baseArgs() + " --images 'left=" + dir +
                       "/a_%03d.png' --images 'right=" + dir + "/b_%03d.png' --output " + dir + "/p.csv");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto rows = readCsv(dir + "/p.csv");
  ASSERT_EQ(rows.size(), 4u);      // every frame found from 0
  EXPECT_EQ(rows[0].size(), 23u);  // no ground truth columns
  for (int i = 1; i <= 3; ++i) {
    EXPECT_EQ(rows[i][1], "ok");
    EXPECT_NEAR(std::stod(rows[i][2]), 20e-6 * (i - 1), 3e-6);
  }
  // A frame of another size is a failed run that writes nothing.
  cv::imwrite(dir + "/b_001.png", cv::Mat(100, 100, CV_8UC1, cv::Scalar(0)));
  const test::CommandResult bad =
      test::runCommand(test::app("semvs-track-model") + " " + baseArgs() + " --images 'left=" + dir +
                       "/a_%03d.png' --images 'right=" + dir + "/b_%03d.png' --output " + dir + "/q.csv");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("b_001.png: expected a 640x480 image (view 'right'), got 100x100"),
            std::string::npos)
      << bad.err;
  EXPECT_FALSE(fs::exists(dir + "/q.csv"));
}

}  // namespace
}  // namespace semvs
