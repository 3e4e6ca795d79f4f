// What the tools accept as input: only regular files (a FIFO, a directory or a device is refused at once, as
// a usage error), numbers that are finite and within their documented bounds, no empty paths, image headers
// checked before decoding; each refusal one line on stderr naming the file or the option.
#include "cli_test_support.hpp"

#include <opencv2/imgcodecs.hpp>

#include <gtest/gtest.h>

#include <sys/stat.h>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace semvs {
namespace {

namespace fs = std::filesystem;

const std::string kGrid = "/usr/share/visp-images-data/ViSP-images/calibration/grid36-0";

std::string defaultScene() {
  return test::dataPath("scenes/default.yaml");
}

// Runs a tool under `timeout`, so that a tool that blocks fails the test instead of hanging it (124).
test::CommandResult runTool(const std::string& tool, const std::string& args, const std::string& cwd = ".") {
  return test::runCommand("cd " + cwd + " && timeout 30 " + test::app(tool) + " " + args);
}

TEST(InputsCli, FifoAsSceneIsRefusedAtOnceAsUsage) {
  const std::string dir = test::scratchDirectory("InputsCliFifo");
  const std::string fifo = dir + "/scene.yaml";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  for (const char* tool : {"semvs-simulate", "semvs-servo", "semvs-autofocus"}) {
    const std::string args = std::string("--scene ") + fifo +
                             (tool == std::string("semvs-simulate")    ? " --frame " + dir + "/f.png"
                              : tool == std::string("semvs-autofocus") ? " --method fit"
                                                                       : "");
    test::expectOneLine(runTool(tool, args), 2, fifo + ": is a FIFO (named pipe)", args);
  }
}

TEST(InputsCli, DirectoryAsSceneIsRefusedAsUsage) {
  const std::string dir = test::scratchDirectory("InputsCliDirectory");
  const std::string args = "--scene " + dir + " --frame " + dir + "/f.png";
  const test::CommandResult r = runTool("semvs-simulate", args);
  test::expectOneLine(r, 2, dir + ": is a directory, expected a scene file", args);
  EXPECT_EQ(r.err.find("basic_filebuf"), std::string::npos) << r.err;
}

TEST(InputsCli, DevZeroAsPatternIsRefusedAsUsage) {
  const std::string dir = test::scratchDirectory("InputsCliDevZero");
  std::string args = "--scene " + defaultScene() + " --calibration-set 2 --pattern /dev/zero --out " + dir;
  test::expectOneLine(runTool("semvs-simulate", args), 2, "/dev/zero: is a device", args);
  args = "--pattern /dev/zero --model parallel --output " + dir + "/c.yaml " + kGrid + "1.pgm";
  test::expectOneLine(runTool("semvs-calibrate", args), 2, "/dev/zero: is a device", args);
}

TEST(InputsCli, NanAndInfiniteNumbersAreUsageErrors) {
  const std::string dir = test::scratchDirectory("InputsCliNan");
  for (const char* value : {"nan", "inf", "-3"}) {
    const std::string args = "--pattern " + test::dataPath("patterns/chessboard_9x7_5um.yaml") +
                             " --model parallel --magnification " + value + " --output " + dir + "/c.yaml " +
                             kGrid + "1.pgm";
    test::expectOneLine(runTool("semvs-calibrate", args), 2, "--magnification", args);
  }
  const std::string args = "--scene " + defaultScene() + " --method fit --initial-defocus nan";
  test::expectOneLine(runTool("semvs-autofocus", args), 2, "--initial-defocus", args);
}

TEST(InputsCli, ScanSpeedOptionsOutsideTheMicroscopesOrTogetherAreUsageErrors) {
  for (const char* speed : {"0", "9", "nan"}) {
    const std::string args = "--scene " + defaultScene() + " --slowest-scan-speed " + speed;
    test::expectOneLine(runTool("semvs-servo", args), 2, "--slowest-scan-speed", args);
  }
  const std::string args = "--scene " + defaultScene() + " --slowest-scan-speed 4 --keep-scan-speed";
  test::expectOneLine(runTool("semvs-servo", args), 2, "--keep-scan-speed", args);
}

TEST(InputsCli, FramesBeyondTheBudgetAreUsageErrors) {
  for (const char* method : {"dynamic", "fit"}) {
    for (const char* frames : {"100000000", "2147483647"}) {
      const std::string args = "--scene " + defaultScene() + " --method " + method + " --frames " + frames;
      test::expectOneLine(runTool("semvs-autofocus", args), 2, "--frames", args);
    }
  }
}

TEST(InputsCli, EmptyOutputPathsAreUsageErrors) {
  const std::string dir = test::scratchDirectory("InputsCliEmpty");
  struct Case {
    std::string tool, args, option;
  } cases[] = {
      {"semvs-servo", "--scene " + defaultScene() + " --json ''", "--json"},
      {"semvs-autofocus", "--scene " + defaultScene() + " --method fit --json ''", "--json"},
      {"semvs-autofocus", "--scene " + defaultScene() + " --method fit --plots ''", "--plots"},
      {"semvs-simulate", "--scene " + defaultScene() + " --focus-sweep 4.9e-3:5.1e-3:1e-4 --out ''", "--out"},
      {"semvs-simulate", "--scene " + defaultScene() + " --frame ''", "--frame"},
      {"semvs-calibrate",
       "--pattern " + test::dataPath("patterns/chessboard_9x7_5um.yaml") + " --model parallel --output '' " +
           kGrid + "1.pgm",
       "--output"},
  };
  for (const Case& c : cases) {
    const test::CommandResult r = runTool(c.tool, c.args, dir);  // "" would mean dir itself
    test::expectOneLine(r, 2, c.option, c.args);
    EXPECT_NE(r.err.find("empty"), std::string::npos) << r.err;
  }
  EXPECT_TRUE(fs::is_empty(dir));
}

TEST(InputsCli, SceneBeyondTheRenderBudgetFailsFastNamingTheKey) {
  const std::string dir = test::scratchDirectory("InputsCliBudget");
  std::ifstream in(defaultScene());
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // At 20000x a 1 mm aperture blurs the start pose's 30 um of defocus to sigma = 460 pixels.
  text.replace(text.find("aperture: 30.0e-6"), 17, "aperture: 1.0e-3");
  text.replace(text.find("magnification: 1000"), 19, "magnification: 20000");
  text.replace(text.find("../textures"), 11, test::dataPath("textures"));
  std::ofstream(dir + "/scene.yaml") << text;
  const std::string args = "--scene " + dir + "/scene.yaml --frame " + dir + "/f.png";
  test::expectOneLine(runTool("semvs-simulate", args), 1, "scene.yaml: key 'sem.aperture': the beam blur",
                      args);
  EXPECT_FALSE(fs::exists(dir + "/f.png"));
}

// A PNG whose header claims 100000 x 100000 pixels and a PNG cut short: both fatal, one line naming the
// file, and nothing from libpng or OpenCV on stderr.
TEST(InputsCli, HugeHeaderAndTruncatedPngAreFatalWithOneLine) {
  if (!fs::exists(kGrid + "1.pgm")) GTEST_SKIP() << "visp-images-data is not installed";
  const std::string dir = test::scratchDirectory("InputsCliPng");
  std::vector<uchar> png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat(64, 64, CV_8UC1, cv::Scalar(128)), png));
  std::string bytes(png.begin(), png.end());
  std::string huge = bytes;
  for (int i = 0; i < 2; ++i) {  // width then height, big-endian 100000
    const unsigned v = 100000;
    for (int b = 0; b < 4; ++b) huge[16 + 4 * i + b] = static_cast<char>((v >> (24 - 8 * b)) & 0xff);
  }
  std::ofstream(dir + "/huge.png", std::ios::binary) << huge;
  std::ofstream(dir + "/cut.png", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  struct Case {
    std::string file, must_contain;
  } cases[] = {{dir + "/huge.png", "huge.png: the image header says 100000 x 100000 pixels"},
               {dir + "/cut.png", "cut.png: truncated PNG"}};
  for (const Case& c : cases) {
    std::string images;
    for (int i = 1; i <= 4; ++i) images += " " + kGrid + std::to_string(i) + ".pgm";
    const std::string args = "--pattern " + dir + "/grid.yaml --model perspective --output " + dir +
                             "/c.yaml" + images + " " + c.file;
    std::ofstream(dir + "/grid.yaml") << "type: circles\ncols: 6\nrows: 6\nspacing: 0.03\n";
    const test::CommandResult r = runTool("semvs-calibrate", args);
    EXPECT_EQ(r.exit_code, 1) << r.err;
    EXPECT_EQ(r.err.find("libpng"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("WARN"), std::string::npos) << r.err;
    // The last line is the error; the lines before are the per-image progress of the detection.
    std::string err = r.err;
    while (!err.empty() && err.back() == '\n') err.pop_back();
    const std::string last = err.substr(err.rfind('\n') + 1);
    EXPECT_EQ(last.rfind("semvs-calibrate: error: ", 0), 0u) << r.err;
    EXPECT_NE(last.find(c.must_contain), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir + "/c.yaml"));
  }
}

TEST(InputsCli, UnreachableDesiredPoseNamesItsKey) {
  const std::string dir = test::scratchDirectory("InputsCliDesired");
  std::ifstream in(defaultScene());
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  text.replace(text.find("desired_pose: [0, 0, 0, 5.0, 0, 0]"), 34, "desired_pose: [0, 0, 0, 20.0, 0, 0]");
  text.replace(text.find("../textures"), 11, test::dataPath("textures"));
  std::ofstream(dir + "/scene.yaml") << text;
  const std::string args = "--scene " + dir + "/scene.yaml";
  const test::CommandResult r = runTool("semvs-servo", args);
  test::expectOneLine(r, 1, "scene.yaml: key 'stage.desired_pose'", args);
  EXPECT_EQ(r.err.find("initial_pose"), std::string::npos) << r.err;
}

// Every line a tool printed on stderr is its own ("PROGRAM: ..."), none a library's.
void expectOnlyOwnLines(const test::CommandResult& r, const std::string& program) {
  std::istringstream in(r.err);
  std::string line;
  while (std::getline(in, line))
    EXPECT_EQ(line.rfind(program + ": ", 0), 0u) << "'" << line << "' in:\n" << r.err;
}

// libjpeg wrote "Corrupt JPEG data: ..." on the tool's stderr, and the damaged view was used.
TEST(InputsCli, CorruptJpegIsFatalWithTheToolsOwnLinesOnly) {
  if (!fs::exists(kGrid + "1.pgm")) GTEST_SKIP() << "visp-images-data is not installed";
  const std::string dir = test::scratchDirectory("InputsCliJpeg");
  cv::Mat noise(256, 256, CV_8UC1);
  cv::randu(noise, 0, 255);
  std::vector<uchar> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", noise, jpeg));
  // Cut in the scan and closed with an end-of-image marker.
  test::writeFile(dir + "/cut.jpg", std::string(jpeg.begin(), jpeg.begin() + jpeg.size() / 2) + "\xff\xd9");
  test::writeFile(dir + "/grid.yaml", "type: circles\ncols: 6\nrows: 6\nspacing: 0.03\n");
  std::string images;
  for (int i = 1; i <= 4; ++i) images += " " + kGrid + std::to_string(i) + ".pgm";
  const test::CommandResult r =
      runTool("semvs-calibrate", "--pattern " + dir + "/grid.yaml --model perspective --output " + dir +
                                     "/c.yaml" + images + " " + dir + "/cut.jpg");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  expectOnlyOwnLines(r, "semvs-calibrate");
  EXPECT_NE(r.err.find("semvs-calibrate: error: " + dir +
                       "/cut.jpg: corrupt image data (the decoder says: Corrupt JPEG data: premature end"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(dir + "/c.yaml"));
}

// cols: 2 passed the loader, and OpenCV's multi-line exception text became each view's progress line.
TEST(InputsCli, ChessboardOfTwoColumnsIsRefusedInOneLineNamingTheKey) {
  if (!fs::exists(kGrid + "1.pgm")) GTEST_SKIP() << "visp-images-data is not installed";
  const std::string dir = test::scratchDirectory("InputsCliTwoCols");
  test::writeFile(dir + "/board.yaml", "type: chessboard\ncols: 2\nrows: 5\nspacing: 0.03\n");
  const std::string args = "--pattern " + dir + "/board.yaml --model perspective --output " + dir +
                           "/c.yaml " + kGrid + "1.pgm " + kGrid + "2.pgm";
  const test::CommandResult r = runTool("semvs-calibrate", args);
  test::expectOneLine(r, 1, "board.yaml': key 'cols': expected an integer in [3, 200]", args);
  expectOnlyOwnLines(r, "semvs-calibrate");
}

// Duplicate keys were taken (the last won), and any finite speed was commanded.
TEST(InputsCli, MotionWithAKeyTwiceOrBeyondTheStageIsAUsageError) {
  const struct {
    std::string motion, must_contain;
  } cases[] = {
      {"sine:axis=z,max_speed=10e-6,max_speed=1e-6", "key 'max_speed' is given twice"},
      {"sine:axis=z,max_speed=nan", "max_speed = 'nan': expected a finite number in [-1, 1] m/s"},
      {"sine:axis=z,max_speed=1e300", "expected a finite number in [-1, 1] m/s"},
      {"sine:axis=z,max_speed=0.5,period=20", "max_speed 0.5 m/s exceeds the stage's 0.001 m/s"},
      {"sine:axis=z,max_speed=1e-3,period=0.2", "peak acceleration"},
      {"rotate:axis=x,speed_deg=90", "speed_deg 90 deg/s exceeds the stage's"},
  };
  for (const auto& c : cases) {
    const std::string args =
        "--scene " + defaultScene() + " --method dynamic --frames 2 --motion '" + c.motion + "'";
    const test::CommandResult r = runTool("semvs-autofocus", args);
    test::expectOneLine(r, 2, "--motion", args);
    EXPECT_NE(r.err.find(c.must_contain), std::string::npos) << args << "\n" << r.err;
  }
}

}  // namespace
}  // namespace semvs
