// The tools' outputs never destroy anything (docs/outputs.md): an output onto a device node or a FIFO, or
// onto one of the run's inputs, is refused with exit 2 and one line naming it; a run whose later output
// fails leaves the earlier ones as they were; a focus sweep is checked whole before its first frame.
#include "cli_test_support.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace semvs {
namespace {

namespace fs = std::filesystem;

// Exit 2 with one line on stderr that contains `what`.
void expectRefused(const test::CommandResult& r, const std::string& what) {
  test::expectOneLine(r, 2, what);
}

TEST(OutputsCli, ServoLogOntoTheSceneIsRefusedAndTheSceneKept) {
  const std::string dir = test::scratchDirectory("OutputsServoScene");
  const std::string scene = test::sceneCopy(dir);
  const std::string before = test::readFile(scene);
  const test::CommandResult r = test::runCommand(test::app("semvs-servo") + " --scene " + scene + " --log " +
                                                 scene + " --max-iterations 2");
  expectRefused(r, "--log '" + scene + "' is the input --scene");
  EXPECT_EQ(test::readFile(scene), before);
}

TEST(OutputsCli, ServoFailingJsonLeavesTheLogAndPlotsUnwritten) {
  const std::string dir = test::scratchDirectory("OutputsServoAllOrNothing");
  const std::string scene = test::sceneCopy(dir);
  test::writeFile(dir + "/run.csv", "old log\n");
  const test::CommandResult r = test::runCommand(test::app("semvs-servo") + " --scene " + scene + " --log " +
                                                 dir + "/run.csv --plots " + dir + "/plots --json " + dir +
                                                 "/no_such_dir/run.json --max-iterations 2");
  expectRefused(r, "--json '" + dir + "/no_such_dir/run.json': directory");
  EXPECT_EQ(test::readFile(dir + "/run.csv"), "old log\n");
  EXPECT_FALSE(fs::exists(dir + "/plots"));
}

class CalibrateOutputs : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string grid = "/usr/share/visp-images-data/ViSP-images/calibration/grid36-0";
    if (!fs::exists(grid + "1.pgm")) GTEST_SKIP() << "visp-images-data is not installed";
    dir_ = test::scratchDirectory("OutputsCalibrate");
    test::writeFile(dir_ + "/grid.yaml", "type: circles\ncols: 6\nrows: 6\nspacing: 0.03\n");
    // Copies: on a tool that overwrites its inputs the test must not destroy the installed images.
    for (int i = 1; i <= 4; ++i) {
      const std::string image = dir_ + "/grid" + std::to_string(i) + ".pgm";
      fs::copy_file(grid + std::to_string(i) + ".pgm", image);
      images_ += " " + image;
    }
    first_ = dir_ + "/grid1.pgm";
    first_bytes_ = test::readFile(first_);
  }
  test::CommandResult calibrate(const std::string& args) {
    return test::runCommand(test::app("semvs-calibrate") + " --pattern " + dir_ +
                            "/grid.yaml --model perspective " + args + images_);
  }
  std::string dir_, images_, first_, first_bytes_;
};

TEST_F(CalibrateOutputs, ReportOntoAnImageIsRefusedAndTheImageKept) {
  expectRefused(calibrate("--output " + dir_ + "/calib.yaml --report " + first_),
                "--report '" + first_ + "' is the input image");
  EXPECT_EQ(test::readFile(first_), first_bytes_);
  EXPECT_FALSE(fs::exists(dir_ + "/calib.yaml"));
}

TEST_F(CalibrateOutputs, OutputOntoAnImageThePatternOrTheApproximatePosesIsRefused) {
  expectRefused(calibrate("--output " + first_), "--output '" + first_ + "' is the input image");
  EXPECT_EQ(test::readFile(first_), first_bytes_);
  const std::string pattern = test::readFile(dir_ + "/grid.yaml");
  expectRefused(calibrate("--output " + dir_ + "/grid.yaml"), "is the input --pattern");
  EXPECT_EQ(test::readFile(dir_ + "/grid.yaml"), pattern);
  test::writeFile(dir_ + "/poses.json", "[]");
  expectRefused(
      calibrate("--output " + dir_ + "/sub/../poses.json --approximate-poses " + dir_ + "/poses.json"),
      "is the input --approximate-poses");
  EXPECT_EQ(test::readFile(dir_ + "/poses.json"), "[]");
}

// The ViSP XML beside calib.yaml cannot be written (a directory of that name): the report and the plots,
// written before it on the unfixed tool, must not be either.
TEST_F(CalibrateOutputs, UnwritableXmlLeavesTheReportAndPlotsUnwritten) {
  test::writeFile(dir_ + "/report.json", "old report\n");
  fs::create_directories(dir_ + "/calib.xml");
  const test::CommandResult r = calibrate("--output " + dir_ + "/calib.yaml --report " + dir_ +
                                          "/report.json --plots " + dir_ + "/plots");
  expectRefused(r, "calib.xml' is a directory");
  EXPECT_EQ(test::readFile(dir_ + "/report.json"), "old report\n");
  EXPECT_FALSE(fs::exists(dir_ + "/plots"));
  EXPECT_FALSE(fs::exists(dir_ + "/calib.yaml"));
}

TEST(OutputsCli, JsonOntoAFifoIsRefusedAndStaysAFifo) {
  const std::string dir = test::scratchDirectory("OutputsFifo");
  const std::string fifo = dir + "/af.json";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0666), 0);
  const test::CommandResult r = test::runCommand(test::app("semvs-autofocus") + " --scene " +
                                                 test::sceneCopy(dir) + " --method fit --json " + fifo);
  expectRefused(r, "--json '" + fifo + "' exists and is a FIFO");
  EXPECT_TRUE(fs::is_fifo(fifo));
}

TEST(OutputsCli, FrameOntoACharacterDeviceIsRefusedAndStaysADevice) {
  if (::geteuid() != 0) GTEST_SKIP() << "creating a character device needs root";
  const std::string dir = test::scratchDirectory("OutputsDevice");
  const std::string node = dir + "/null.png";  // the same device as /dev/null
  ASSERT_EQ(::mknod(node.c_str(), S_IFCHR | 0666, makedev(1, 3)), 0);
  const test::CommandResult r =
      test::runCommand(test::app("semvs-simulate") + " --scene " + test::sceneCopy(dir) + " --frame " + node);
  expectRefused(r, "--frame '" + node + "' exists and is a character device");
  EXPECT_TRUE(fs::is_character_file(node));
}

TEST(OutputsCli, AutofocusFailingLogLeavesTheOldJsonUntouched) {
  const std::string dir = test::scratchDirectory("OutputsAutofocus");
  test::writeFile(dir + "/af.json", "old json\n");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-autofocus") + " --scene " + test::sceneCopy(dir) +
                       " --method fit --json " + dir + "/af.json --log " + dir + "/no_such_dir/af.csv");
  expectRefused(r, "--log '" + dir + "/no_such_dir/af.csv': directory");
  EXPECT_EQ(test::readFile(dir + "/af.json"), "old json\n");
}

// 4.9 mm to 60 mm in 5 mm steps: the 11th working distance, 54.9 mm, is past the microscope's 50 mm.
TEST(OutputsCli, FocusSweepRangeIsRefusedBeforeAnyFrameIsWritten) {
  const std::string dir = test::scratchDirectory("OutputsSweepRange");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-simulate") + " --scene " + test::sceneCopy(dir) +
                       " --focus-sweep 4.9e-3:60e-3:5e-3 --out " + dir + "/sweep");
  // The range is refused at parse time (TO = 60 mm is beyond every SEM's working distance), so no frame
  // exists.
  expectRefused(r, "--focus-sweep: FROM and TO must be working distances in [0.001, 0.05] m");
  EXPECT_FALSE(fs::exists(dir + "/sweep"));
}

// --out is the scene's directory and the scene is called sweep.csv: the sweep would write over it.
TEST(OutputsCli, FileInAnOutputDirectoryThatIsAnInputIsRefused) {
  const std::string dir = test::scratchDirectory("OutputsSweepInput");
  const std::string scene = test::sceneCopy(dir, "sweep.csv");
  const std::string before = test::readFile(scene);
  const test::CommandResult r = test::runCommand(test::app("semvs-simulate") + " --scene " + scene +
                                                 " --focus-sweep 4.99e-3:5.01e-3:20e-6 --out " + dir);
  expectRefused(r, "--out '" + dir + "/sweep.csv' is the input --scene");
  EXPECT_EQ(test::readFile(scene), before);
  EXPECT_FALSE(fs::exists(dir + "/frame_0000.png"));
}

// Found only when the first output was staged, after the run (and its stage motion) had been done.
TEST(OutputsCli, ServoPlotsUnderARegularFileAreRefusedBeforeTheRun) {
  const std::string dir = test::scratchDirectory("OutputsServoPlotsUnderFile");
  test::writeFile(dir + "/notes.txt", "notes");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-servo") + " --scene " + test::sceneCopy(dir) + " --plots " + dir +
                       "/notes.txt/plots --max-iterations 2");
  expectRefused(r, "'" + dir + "/notes.txt' is a regular file, not a directory");
  EXPECT_EQ(r.out, "");  // no iteration ran
  EXPECT_EQ(test::readFile(dir + "/notes.txt"), "notes");
}

TEST(OutputsCli, AutofocusJsonAndPlotsAtOnePathAreRefusedBeforeTheRun) {
  const std::string dir = test::scratchDirectory("OutputsAutofocusSamePath");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-autofocus") + " --scene " + test::sceneCopy(dir) +
                       " --method fit --json " + dir + "/out --plots " + dir + "/out");
  expectRefused(r, "--json '" + dir + "/out' is a file and --plots '" + dir + "/out' a directory");
  EXPECT_EQ(r.out, "");
  EXPECT_FALSE(fs::exists(dir + "/out"));
}

TEST(OutputsCli, SimulateFrameWithAnExtensionOpenCVCannotWriteIsRefusedBeforeRendering) {
  const std::string dir = test::scratchDirectory("OutputsFrameExtension");
  const test::CommandResult r = test::runCommand(test::app("semvs-simulate") + " --scene " +
                                                 test::sceneCopy(dir) + " --frame " + dir + "/frame.xyz");
  expectRefused(r, "--frame '" + dir + "/frame.xyz': expected an image file name ending in .png");
  EXPECT_FALSE(fs::exists(dir + "/frame.xyz"));
}

TEST(OutputsCli, ServoLogInADirectoryThatRefusesNewFilesIsRefusedBeforeTheRun) {
  if (!fs::is_directory("/sys") || ::open("/sys/.semvs", O_WRONLY | O_CREAT | O_EXCL, 0600) >= 0)
    GTEST_SKIP() << "needs a /sys that refuses new files";
  const std::string dir = test::scratchDirectory("OutputsServoUnwritable");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-servo") + " --scene " + test::sceneCopy(dir) +
                       " --log /sys/semvs_run.csv --max-iterations 2");
  expectRefused(r, "--log '/sys/semvs_run.csv': cannot write in directory '/sys'");
  EXPECT_EQ(r.out, "");
}

TEST(OutputsCli, JsonOntoADanglingSymlinkIsRefusedAndTheLinkKept) {
  const std::string dir = test::scratchDirectory("OutputsDanglingLink");
  fs::create_symlink("gone.json", dir + "/af.json");
  const test::CommandResult r =
      test::runCommand(test::app("semvs-autofocus") + " --scene " + test::sceneCopy(dir) +
                       " --method fit --json " + dir + "/af.json");
  expectRefused(r, "is a symlink to 'gone.json', which does not exist");
  EXPECT_TRUE(fs::is_symlink(dir + "/af.json"));
  EXPECT_FALSE(fs::exists(dir + "/gone.json"));
}

}  // namespace
}  // namespace semvs
