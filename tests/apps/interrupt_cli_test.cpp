// Ctrl-C and SIGTERM in the tools (docs/outputs.md, "Interrupting a tool"): a tool signalled in the middle
// of its run stops the stage (the loop ends "stopped by request"), commits no output, leaves no temporary
// behind, prints one line and exits with 128 + the signal; a second signal ends it at once, temporaries
// removed all the same.
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

namespace semvs {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A copy of the default scene in `dir`, its texture named by absolute path.
std::string writeScene(const std::string& dir) {
  std::string text = slurp(test::dataPath("scenes/default.yaml"));
  const std::string relative = "../textures/gold.png";
  text.replace(text.find(relative), relative.size(), test::dataPath("textures/gold.png"));
  std::ofstream(dir + "/scene.yaml", std::ios::binary) << text;
  return dir + "/scene.yaml";
}

// Every file under `dir` whose name holds ".tmp" (OutputSet's temporaries are .NAME.tmpXXXX).
std::vector<std::string> temporaries(const std::string& dir) {
  std::vector<std::string> found;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().filename().string().find(".tmp") != std::string::npos) found.push_back(e.path().string());
  return found;
}

struct Interrupted {
  bool exited = false;  // by exit(), not killed by a signal
  int exit_code = -1;
  std::string out, err;
};

// Starts the tool with its streams in files under `dir`, waits until `ready` appears on its stdout or
// stderr, sends `signals` one right after the other, and waits for it to end (at most 5 minutes).
Interrupted runAndSignal(const std::string& dir, const std::vector<std::string>& argv_in,
                         const std::string& ready, const std::vector<int>& signals) {
  const std::string out_file = dir + "/stdout.txt", err_file = dir + "/stderr.txt";
  std::vector<char*> argv;
  for (const std::string& a : argv_in) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int o = ::open(out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(o, 1);
    dup2(e, 2);
    execv(argv[0], argv.data());
    _exit(127);
  }
  Interrupted r;
  if (pid < 0) return r;
  const auto deadline = Clock::now() + std::chrono::minutes(5);
  int status = 0;
  bool ended = false;
  while (Clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) {  // ended before it was ready: the test fails below
      ended = true;
      break;
    }
    if ((slurp(out_file) + slurp(err_file)).find(ready) != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (!ended) {
    for (int sig : signals) kill(pid, sig);
    while (Clock::now() < deadline && waitpid(pid, &status, WNOHANG) != pid)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (Clock::now() >= deadline) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
    }
  }
  r.exited = WIFEXITED(status);
  r.exit_code = r.exited ? WEXITSTATUS(status) : -1;
  r.out = slurp(out_file);
  r.err = slurp(err_file);
  return r;
}

std::string lastLine(const std::string& s) {
  const size_t end = s.size() && s.back() == '\n' ? s.size() - 1 : s.size();
  const size_t start = s.rfind('\n', end == 0 ? 0 : end - 1);
  return s.substr(start == std::string::npos ? 0 : start + 1,
                  end - (start == std::string::npos ? 0 : start + 1));
}

void expectContains(const std::string& text, const std::string& what) {
  EXPECT_NE(text.find(what), std::string::npos) << "expected '" << what << "' in: " << text;
}

TEST(InterruptCli, SigintDuringAServoRunStopsTheStageWritesNothingAndExits130) {
  const std::string dir = test::scratchDirectory("InterruptServo");
  const std::string scene = writeScene(dir);
  const Interrupted r =
      runAndSignal(dir,
                   {test::app("semvs-servo"), "--scene", scene, "--json", dir + "/run.json", "--log",
                    dir + "/run.csv", "--plots", dir + "/plots", "--max-iterations", "100000"},
                   "iter   6 ", {SIGINT});  // in velocity control
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 130) << r.err;
  EXPECT_EQ(test::lineCount(r.err), 1) << r.err;
  expectContains(r.err, "semvs-servo: interrupted by SIGINT: servo: not converged");
  expectContains(r.err, "stopped by request");
  expectContains(r.err, "stage stopped; no outputs written");
  EXPECT_FALSE(fs::exists(dir + "/run.json"));
  EXPECT_FALSE(fs::exists(dir + "/run.csv"));
  EXPECT_FALSE(fs::exists(dir + "/plots"));
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

TEST(InterruptCli, SigintDuringAMovingSampleAutofocusStopsTheStageWritesNothingAndExits130) {
  const std::string dir = test::scratchDirectory("InterruptAutofocus");
  const std::string scene = writeScene(dir);
  const Interrupted r =
      runAndSignal(dir,
                   {test::app("semvs-autofocus"), "--scene", scene, "--method", "dynamic", "--motion",
                    "sine:axis=z,max_speed=20e-6,period=4", "--frames", "2000", "--json", dir + "/af.json",
                    "--log", dir + "/af.csv", "--plots", dir + "/plots"},
                   " of 2000 (frame)", {SIGINT});
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 130) << r.err;
  expectContains(r.err, "semvs-autofocus: interrupted by SIGINT: dynamic: stopped by request");
  expectContains(r.err, "stage stopped; no outputs written");
  // The progress lines, then the one line.
  EXPECT_EQ(lastLine(r.err).rfind("semvs-autofocus: interrupted by SIGINT", 0), 0u) << r.err;
  EXPECT_FALSE(fs::exists(dir + "/af.json"));
  EXPECT_FALSE(fs::exists(dir + "/af.csv"));
  EXPECT_FALSE(fs::exists(dir + "/plots"));
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

// A focus sweep stages each frame as it renders it: an interrupted sweep has temporaries to remove.
TEST(InterruptCli, SigtermDuringAFocusSweepRemovesItsStagedFramesAndExits143) {
  const std::string dir = test::scratchDirectory("InterruptSweep");
  const std::string scene = writeScene(dir);
  const Interrupted r = runAndSignal(dir,
                                     {test::app("semvs-simulate"), "--scene", scene, "--focus-sweep",
                                      "4.5e-3:5.5e-3:2e-6", "--out", dir + "/sweep"},
                                     "semvs-simulate: ", {SIGTERM});
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 143) << r.err;
  expectContains(r.err, "semvs-simulate: interrupted by SIGTERM: at frame ");
  expectContains(r.err, "no outputs written");
  EXPECT_FALSE(fs::exists(dir + "/sweep"));
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

// The second signal does not wait for the loop: the process ends in the handler, which unlinks the
// temporaries from its fixed table.
TEST(InterruptCli, ASecondSignalEndsAFocusSweepAtOnceAndStillRemovesItsTemporaries) {
  const std::string dir = test::scratchDirectory("InterruptSweepTwice");
  const std::string scene = writeScene(dir);
  const Interrupted r = runAndSignal(dir,
                                     {test::app("semvs-simulate"), "--scene", scene, "--focus-sweep",
                                      "4.5e-3:5.5e-3:2e-6", "--out", dir + "/sweep"},
                                     "semvs-simulate: ", {SIGINT, SIGTERM});
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 143) << r.err;  // 128 + the second signal, from the handler
  EXPECT_EQ(r.err.find("interrupted"), std::string::npos) << r.err;  // no unwinding, no line
  EXPECT_TRUE(fs::exists(dir + "/sweep"));  // the directory it made stays (empty): only files are unlinked
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

}  // namespace
}  // namespace semvs
