// OutputSet: outputs that never destroy anything. A target that is not a regular file is refused and left as
// it was; an output that is an input (through a symlink, "..", a hard link) is refused; the outputs of a set
// are written all or none.
#include "semvs/io/output_set.hpp"

#include "semvs/io/atomic_file.hpp"
#include "semvs/io/usage_error.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/wait.h>
#include <unistd.h>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace semvs {
namespace {

namespace fs = std::filesystem;

// Every entry of dir, so that a test sees a temporary left behind.
std::vector<std::string> entries(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string usageErrorOf(OutputSet& outputs) {
  try {
    outputs.check();
  } catch (const UsageError& e) {
    return e.what();
  }
  return "";
}

TEST(OutputSet, FifoTargetIsRefusedAndStaysAFifo) {
  const std::string dir = test::scratchDirectory("OutputSetFifo");
  const std::string fifo = dir + "/pipe";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0666), 0);
  OutputSet outputs;
  outputs.addOutput(fifo, "--json");
  const std::string message = usageErrorOf(outputs);
  EXPECT_NE(message.find("--json '" + fifo + "' exists and is a FIFO"), std::string::npos) << message;
  EXPECT_TRUE(fs::is_fifo(fifo));
}

TEST(OutputSet, WriteFileAtomicallyRefusesAFifoAndACharacterDevice) {
  const std::string dir = test::scratchDirectory("OutputSetDevice");
  const std::string fifo = dir + "/pipe";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0666), 0);
  EXPECT_THROW(writeFileAtomically(fifo, "x"), UsageError);
  EXPECT_TRUE(fs::is_fifo(fifo));
  if (::geteuid() != 0) GTEST_SKIP() << "creating a character device needs root";
  const std::string null = dir + "/null";
  ASSERT_EQ(::mknod(null.c_str(), S_IFCHR | 0666, makedev(1, 3)), 0);
  EXPECT_THROW(writeFileAtomically(null, "x"), UsageError);
  EXPECT_TRUE(fs::is_character_file(null));
  EXPECT_EQ(entries(dir), (std::vector<std::string>{"null", "pipe"}));
}

TEST(OutputSet, DirectoryTargetIsRefusedAndAFileWhereADirectoryGoesToo) {
  const std::string dir = test::scratchDirectory("OutputSetDirectory");
  fs::create_directories(dir + "/d");
  test::writeFile(dir + "/f", "file");
  OutputSet a;
  a.addOutput(dir + "/d", "--log");
  EXPECT_NE(usageErrorOf(a).find("is a directory"), std::string::npos);
  OutputSet b;
  b.addOutputDirectory(dir + "/f", "--plots");
  EXPECT_NE(usageErrorOf(b).find("--plots '" + dir + "/f' exists and is a regular file, not a directory"),
            std::string::npos)
      << usageErrorOf(b);
  EXPECT_EQ(test::readFile(dir + "/f"), "file");
}

TEST(OutputSet, OutputThatIsAnInputIsRefusedThroughSymlinkDotDotAndHardLink) {
  const std::string dir = test::scratchDirectory("OutputSetInput");
  fs::create_directories(dir + "/sub");
  test::writeFile(dir + "/scene.yaml", "scene");
  fs::create_symlink(dir + "/scene.yaml", dir + "/link.yaml");
  fs::create_hard_link(dir + "/scene.yaml", dir + "/hard.yaml");
  for (const std::string& out :
       {dir + "/scene.yaml", dir + "/link.yaml", dir + "/sub/../scene.yaml", dir + "/hard.yaml"}) {
    OutputSet outputs;
    outputs.addInput(dir + "/scene.yaml", "--scene");
    outputs.addOutput(out, "--log");
    const std::string message = usageErrorOf(outputs);
    EXPECT_NE(message.find("--log '" + out + "' is the input --scene"), std::string::npos)
        << out << ": " << message;
  }
  // The input named through a symlink, the output directly.
  OutputSet outputs;
  outputs.addInput(dir + "/link.yaml", "--scene");
  outputs.addOutput(dir + "/scene.yaml", "--log");
  EXPECT_NE(usageErrorOf(outputs).find("is the input"), std::string::npos);
  EXPECT_EQ(test::readFile(dir + "/scene.yaml"), "scene");
}

TEST(OutputSet, TwoOutputsNamingOneFileAreRefused) {
  const std::string dir = test::scratchDirectory("OutputSetTwice");
  fs::create_directories(dir + "/sub");
  OutputSet outputs;
  outputs.addOutput(dir + "/a.json", "--json");
  outputs.addOutput(dir + "/sub/../a.json", "--log");
  EXPECT_NE(usageErrorOf(outputs).find("--log '" + dir + "/sub/../a.json' and --json '" + dir +
                                       "/a.json' are the same file"),
            std::string::npos)
      << usageErrorOf(outputs);
}

TEST(OutputSet, EmptyPathAndMissingDirectoryAreRefused) {
  const std::string dir = test::scratchDirectory("OutputSetPaths");
  OutputSet empty;
  empty.addOutput("", "--json");
  EXPECT_NE(usageErrorOf(empty).find("--json: expected a path"), std::string::npos) << usageErrorOf(empty);
  OutputSet missing;
  missing.addOutput(dir + "/no_such_dir/a.json", "--json");
  EXPECT_NE(usageErrorOf(missing).find("directory '" + dir + "/no_such_dir' does not exist"),
            std::string::npos)
      << usageErrorOf(missing);
  // Inside a declared output directory the directory is made when the first file is staged.
  OutputSet inside;
  inside.addOutputDirectory(dir + "/plots/run", "--plots");
  inside.addOutput(dir + "/plots/run/a.png", "--plots");
  EXPECT_NO_THROW(inside.check());
  EXPECT_FALSE(fs::exists(dir + "/plots"));
}

TEST(OutputSet, FailingLaterOutputLeavesEarlierTargetsUnchangedAndNoTemporaries) {
  const std::string dir = test::scratchDirectory("OutputSetAllOrNothing");
  test::writeFile(dir + "/a.json", "old json");
  test::writeFile(dir + "/b.csv", "old csv");
  {
    OutputSet outputs;
    outputs.addOutput(dir + "/a.json", "--json");
    outputs.addOutput(dir + "/b.csv", "--log");
    outputs.addOutputDirectory(dir + "/plots", "--plots");
    outputs.addOutput(dir + "/plots/p.png", "--plots");
    outputs.check();
    outputs.stage(dir + "/a.json", "new json");
    outputs.stageImage(dir + "/plots/p.png", cv::Mat(4, 4, CV_8U, cv::Scalar(1)));
    EXPECT_TRUE(fs::is_directory(dir + "/plots"));
    EXPECT_THROW(outputs.stageWith(dir + "/b.csv",
                                   [](const std::string&) { throw std::runtime_error("the log failed"); }),
                 std::runtime_error);
  }  // not committed: the set cleans up
  EXPECT_EQ(test::readFile(dir + "/a.json"), "old json");
  EXPECT_EQ(test::readFile(dir + "/b.csv"), "old csv");
  EXPECT_EQ(entries(dir), (std::vector<std::string>{"a.json", "b.csv"}));
}

TEST(OutputSet, NothingIsReplacedBeforeCommitAndCommitRenamesAll) {
  const std::string dir = test::scratchDirectory("OutputSetCommit");
  test::writeFile(dir + "/a.json", "old json");
  OutputSet outputs;
  outputs.addOutput(dir + "/a.json", "--json");
  outputs.addOutput(dir + "/b.csv", "--log");
  outputs.addOutputDirectory(dir + "/plots", "--plots");
  outputs.addOutput(dir + "/plots/p.png", "--plots");
  outputs.check();
  outputs.stage(dir + "/a.json", "new json");
  outputs.stage(dir + "/b.csv", "csv");
  const cv::Mat image(4, 6, CV_8U, cv::Scalar(9));
  outputs.stageImage(dir + "/plots/p.png", image);
  EXPECT_EQ(test::readFile(dir + "/a.json"), "old json");
  EXPECT_FALSE(fs::exists(dir + "/b.csv"));
  EXPECT_EQ(outputs.commit(),
            (std::vector<std::string>{dir + "/a.json", dir + "/b.csv", dir + "/plots/p.png"}));
  EXPECT_EQ(test::readFile(dir + "/a.json"), "new json");
  EXPECT_EQ(test::readFile(dir + "/b.csv"), "csv");
  EXPECT_EQ(test::readFile(dir + "/plots/p.png"), encodeImage("p.png", image));
  EXPECT_EQ(entries(dir), (std::vector<std::string>{"a.json", "b.csv", "plots"}));
  EXPECT_EQ(entries(dir + "/plots"), (std::vector<std::string>{"p.png"}));
}

TEST(OutputSet, TargetThatBecameAFifoBeforeCommitIsRefusedAndNothingIsRenamed) {
  const std::string dir = test::scratchDirectory("OutputSetLateFifo");
  test::writeFile(dir + "/a.json", "old json");
  OutputSet outputs;
  outputs.addOutput(dir + "/a.json", "--json");
  outputs.addOutput(dir + "/b.csv", "--log");
  outputs.check();
  outputs.stage(dir + "/a.json", "new json");
  outputs.stage(dir + "/b.csv", "csv");
  ASSERT_EQ(::mkfifo((dir + "/b.csv").c_str(), 0666), 0);
  EXPECT_THROW(outputs.commit(), UsageError);
  EXPECT_EQ(test::readFile(dir + "/a.json"), "old json");
  EXPECT_TRUE(fs::is_fifo(dir + "/b.csv"));
}

TEST(OutputSet, SymlinkTargetIsWrittenThroughAndStaysALink) {
  const std::string dir = test::scratchDirectory("OutputSetSymlink");
  test::writeFile(dir + "/real.json", "old");
  fs::create_symlink("real.json", dir + "/link.json");
  writeFileAtomically(dir + "/link.json", "new");
  EXPECT_TRUE(fs::is_symlink(dir + "/link.json"));
  EXPECT_EQ(test::readFile(dir + "/real.json"), "new");
}

TEST(OutputSet, StagingAnUndeclaredOutputIsAProgrammingError) {
  const std::string dir = test::scratchDirectory("OutputSetUndeclared");
  OutputSet outputs;
  outputs.addOutput(dir + "/a.json", "--json");
  EXPECT_THROW(outputs.stage(dir + "/b.json", "x"), std::logic_error);
  EXPECT_FALSE(fs::exists(dir + "/b.json"));
}

// The rename puts a new inode in place: it must carry the old file's permissions (a private 0600 report must
// not come back 0644).
TEST(OutputSet, ReplacedFileKeepsItsPermissions) {
  const std::string dir = test::scratchDirectory("OutputSetMode");
  const std::string path = dir + "/private.json";
  test::writeFile(path, "old");
  ASSERT_EQ(::chmod(path.c_str(), 0600), 0);
  writeFileAtomically(path, "new");
  struct stat st;
  ASSERT_EQ(::stat(path.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0600u);
  EXPECT_EQ(test::readFile(path), "new");
}

// Each of these used to pass check() and fail only when the first file was staged, after the run's work.
TEST(OutputSet, DirectoryUnderARegularFileIsRefusedByCheck) {
  const std::string dir = test::scratchDirectory("OutputSetUnderFile");
  test::writeFile(dir + "/notes.txt", "notes");
  OutputSet outputs;
  outputs.addOutputDirectory(dir + "/notes.txt/plots", "--plots");
  outputs.addOutput(dir + "/notes.txt/plots/a.png", "--plots");
  const std::string message = usageErrorOf(outputs);
  EXPECT_NE(message.find("--plots '" + dir + "/notes.txt/plots': '" + dir +
                         "/notes.txt' is a regular file, not a directory"),
            std::string::npos)
      << message;
  EXPECT_EQ(test::readFile(dir + "/notes.txt"), "notes");
}

// /sys refuses new files even to root (whom access() would let write anywhere).
TEST(OutputSet, UnwritableDirectoryIsRefusedByCheck) {
  if (!fs::is_directory("/sys") || ::open("/sys/.semvs", O_WRONLY | O_CREAT | O_EXCL, 0600) >= 0)
    GTEST_SKIP() << "needs a /sys that refuses new files";
  for (const bool directory : {false, true}) {
    OutputSet outputs;
    if (directory) {
      outputs.addOutputDirectory("/sys/semvs_plots", "--plots");
      outputs.addOutput("/sys/semvs_plots/a.png", "--plots");
    } else {
      outputs.addOutput("/sys/run.json", "--json");
    }
    const std::string message = usageErrorOf(outputs);
    EXPECT_NE(message.find(": cannot write in directory '/sys' ("), std::string::npos) << message;
  }
}

TEST(OutputSet, ImageOutputWithAnExtensionOpenCVCannotWriteIsRefusedByCheck) {
  const std::string dir = test::scratchDirectory("OutputSetImageExtension");
  for (const std::string name : {"frame.xyz", "frame"}) {
    OutputSet outputs;
    outputs.addImageOutput(dir + "/" + name, "--frame");
    const std::string message = usageErrorOf(outputs);
    EXPECT_NE(message.find("--frame '" + dir + "/" + name + "': expected an image file name ending in .png"),
              std::string::npos)
        << message;
  }
  OutputSet ok;
  ok.addImageOutput(dir + "/frame.tif", "--frame");
  EXPECT_NO_THROW(ok.check());
}

TEST(OutputSet, FileAndDirectoryAtOnePathAreRefusedByCheck) {
  const std::string dir = test::scratchDirectory("OutputSetFileAndDirectory");
  for (const std::string& plots : {dir + "/out", dir + "/out/plots"}) {
    OutputSet outputs;
    outputs.addOutput(dir + "/out", "--json");
    outputs.addOutputDirectory(plots, "--plots");
    outputs.addOutput(plots + "/a.png", "--plots");
    const std::string message = usageErrorOf(outputs);
    EXPECT_NE(message.find("--json '" + dir + "/out' is a file and --plots '" + plots +
                           "' a directory at the same path"),
              std::string::npos)
        << message;
  }
  EXPECT_FALSE(fs::exists(dir + "/out"));
}

// A rename onto a dangling link replaced the link by a regular file; a loop went the same way.
TEST(OutputSet, DanglingSymlinkAndSymlinkLoopTargetsAreRefusedAndKept) {
  const std::string dir = test::scratchDirectory("OutputSetBrokenLink");
  fs::create_symlink("missing.json", dir + "/dangling.json");
  fs::create_symlink("loop_b", dir + "/loop_a");
  fs::create_symlink("loop_a", dir + "/loop_b");
  struct Case {
    std::string path, must_contain;
  } cases[] = {
      {dir + "/dangling.json", "is a symlink to 'missing.json', which does not exist; refusing to replace"},
      {dir + "/loop_a", "is a symlink loop; refusing to replace it"},
  };
  for (const Case& c : cases) {
    EXPECT_THROW(writeFileAtomically(c.path, "x"), UsageError) << c.path;
    OutputSet outputs;
    outputs.addOutput(c.path, "--json");
    const std::string message = usageErrorOf(outputs);
    EXPECT_NE(message.find(c.must_contain), std::string::npos) << message;
    EXPECT_TRUE(fs::is_symlink(c.path));
  }
  OutputSet plots;
  plots.addOutputDirectory(dir + "/dangling.json", "--plots");
  EXPECT_NE(usageErrorOf(plots).find("which does not exist"), std::string::npos) << usageErrorOf(plots);
  EXPECT_FALSE(fs::exists(dir + "/missing.json"));
}

// A signal handler that ends the process (a tool's second Ctrl-C) may run at any instruction of a staging,
// most often right after open(2) returns, since a signal that comes during a system call is delivered on its
// return: the temporary must be in unlinkTemporariesNow()'s table before the file exists. A child stages
// files in a loop until SIGUSR1 ends it through the handler; no temporary may stay, in any of 300 trials.
extern "C" void unlinkAndExit(int) {
  OutputSet::unlinkTemporariesNow();
  _exit(0);
}

TEST(OutputSet, SignalHandlerThatEndsTheProcessMidStagingLeavesNoTemporaryIn300Trials) {
  const std::string dir = test::scratchDirectory("OutputSetSignalMidStaging");
  std::mt19937 rng(7);
  int left_behind = 0, trials = 0;
  for (int trial = 0; trial < 300; ++trial) {
    int ready[2];
    ASSERT_EQ(::pipe(ready), 0);
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::close(ready[0]);
      signal(SIGUSR1, unlinkAndExit);
      const char byte = 1;
      (void)!::write(ready[1], &byte, 1);
      for (int k = 0;; ++k) {
        OutputSet outputs;
        const std::string path = dir + "/frame_" + std::to_string(k % 8) + ".bin";
        outputs.addOutput(path, "--out");
        outputs.stage(path, "x");
      }
    }
    ::close(ready[1]);
    char byte;
    ASSERT_EQ(::read(ready[0], &byte, 1), 1);
    ::close(ready[0]);
    std::this_thread::sleep_for(std::chrono::microseconds(200 + rng() % 2000));
    ::kill(child, SIGUSR1);
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "trial " << trial;
    ++trials;
    for (const std::string& name : entries(dir)) {
      ++left_behind;
      fs::remove(dir + "/" + name);
    }
  }
  EXPECT_EQ(trials, 300);
  EXPECT_EQ(left_behind, 0) << "temporaries left in " << trials << " trials";
}

}  // namespace
}  // namespace semvs
