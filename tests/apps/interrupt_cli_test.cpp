// Ctrl-C and SIGTERM in the tools (docs/outputs.md, "Interrupting a tool"): a tool signalled in the middle
// of its run stops the stage (the loop ends "stopped by request"), commits no output, leaves no temporary
// behind, prints one line and exits with 128 + the signal; a second signal ends it at once, temporaries
// removed all the same. The copy timeout(1) sends to the tool's process group is no second signal; the same
// signal from another process is.
#include "cli_test_support.hpp"

#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <filesystem>
#include <vector>

namespace semvs {
namespace {

namespace fs = std::filesystem;

// Every file under `dir` whose name holds ".tmp" (OutputSet's temporaries are .NAME.tmpXXXX).
std::vector<std::string> temporaries(const std::string& dir) {
  std::vector<std::string> found;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().filename().string().find(".tmp") != std::string::npos) found.push_back(e.path().string());
  return found;
}

void expectContains(const std::string& text, const std::string& what) {
  EXPECT_NE(text.find(what), std::string::npos) << "expected '" << what << "' in: " << text;
}

TEST(InterruptCli, SigintDuringAServoRunStopsTheStageWritesNothingAndExits130) {
  const std::string dir = test::scratchDirectory("InterruptServo");
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r =
      test::runAndSignal(dir,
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
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r =
      test::runAndSignal(dir,
                         {test::app("semvs-autofocus"), "--scene", scene, "--method", "dynamic", "--motion",
                          "sine:axis=z,max_speed=20e-6,period=4", "--frames", "2000", "--json",
                          dir + "/af.json", "--log", dir + "/af.csv", "--plots", dir + "/plots"},
                         " of 2000 (frame)", {SIGINT});
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 130) << r.err;
  expectContains(r.err, "semvs-autofocus: interrupted by SIGINT: dynamic: stopped by request");
  expectContains(r.err, "stage stopped; no outputs written");
  // The progress lines, then the one line.
  EXPECT_EQ(test::lastLine(r.err).rfind("semvs-autofocus: interrupted by SIGINT", 0), 0u) << r.err;
  EXPECT_FALSE(fs::exists(dir + "/af.json"));
  EXPECT_FALSE(fs::exists(dir + "/af.csv"));
  EXPECT_FALSE(fs::exists(dir + "/plots"));
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

// A focus sweep stages each frame as it renders it: an interrupted sweep has temporaries to remove.
TEST(InterruptCli, SigtermDuringAFocusSweepRemovesItsStagedFramesAndExits143) {
  const std::string dir = test::scratchDirectory("InterruptSweep");
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r =
      test::runAndSignal(dir,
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
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r =
      test::runAndSignal(dir,
                         {test::app("semvs-simulate"), "--scene", scene, "--focus-sweep",
                          "4.5e-3:5.5e-3:2e-6", "--out", dir + "/sweep"},
                         "semvs-simulate: ", {SIGINT, SIGTERM});
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 143) << r.err;  // 128 + the second signal, from the handler
  EXPECT_EQ(r.err.find("interrupted"), std::string::npos) << r.err;  // no unwinding, no line
  EXPECT_TRUE(fs::exists(dir + "/sweep"));  // the directory it made stays (empty): only files are unlinked
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

// timeout(1) signals the tool and then its process group, which holds the tool: each device tool takes SIGINT
// twice and still ends with the one line and exit 130, nothing written (the copy is not a second signal).
TEST(InterruptCli, SigintSentAsTimeoutDoesToEachDeviceToolEndsWithTheOneLineAndExits130) {
  const std::string dir = test::scratchDirectory("InterruptAsTimeout");
  const std::string scene = test::sceneCopy(dir);
  const std::string camera =
      test::writeCalibration(dir + "/calib.yaml", CameraModelKind::kParallel, 1024, 768, 8.97e6, 8.97e6);
  const std::string out = dir + "/out";
  struct Case {
    std::vector<std::string> argv;
    std::string ready;
  } cases[] = {
      {{test::app("semvs-servo"), "--scene", scene, "--max-iterations", "100000", "--json", out + ".json"},
       "iter   6 "},
      {{test::app("semvs-autofocus"), "--scene", scene, "--method", "dynamic", "--motion",
        "sine:axis=z,max_speed=20e-6,period=4", "--frames", "2000", "--json", out + ".json"},
       " of 2000 (frame)"},
      {{test::app("semvs-track"), "--scene", scene, "--frames", "100000", "--output", out + ".csv"},
       "semvs-track: 1 of 100000 (frame)"},
      {{test::app("semvs-track-model"), "--model", test::dataPath("tracking/box_part.cao"), "--views",
        test::dataPath("tracking/two_sem_views.yaml"), "--initial-pose", "0,0,0,4,-3,20", "--simulate",
        "--frames", "100000", "--output", out + ".csv"},
       "semvs-track-model: 1 of 100000 "},
      {{test::app("semvs-calibrate-stage"), "--pattern", test::dataPath("patterns/chessboard_9x7_5um.yaml"),
        "--scene", scene, "--camera", camera, "--views", "200", "--output", out + ".yaml"},
       "semvs-calibrate-stage: 1 of 200 (view)"},
  };
  for (const Case& c : cases) {
    const std::string tool = fs::path(c.argv[0]).filename().string();
    const test::SignalledRun r = test::runAndSignalAsTimeout(dir, c.argv, c.ready, SIGINT);
    ASSERT_TRUE(r.exited) << tool << "\n" << r.err;
    EXPECT_EQ(r.exit_code, 130) << tool << "\n" << r.err;
    EXPECT_EQ(test::lastLine(r.err).rfind(tool + ": interrupted by SIGINT: ", 0), 0u) << r.err;
    expectContains(test::lastLine(r.err), "no outputs written");
    for (const char* ext : {".json", ".csv", ".yaml"}) EXPECT_FALSE(fs::exists(out + ext)) << tool;
    EXPECT_TRUE(temporaries(dir).empty()) << tool << ": " << temporaries(dir).front();
  }
}

// The copy rule does not swallow a second request: SIGINT from another process once the tool has taken the
// first still ends it at once, from the handler (exit 130, no line).
TEST(InterruptCli, ASecondSigintFromAnotherProcessEndsAFocusSweepAtOnce) {
  const std::string dir = test::scratchDirectory("InterruptSweepTwoSenders");
  const std::string scene = test::sceneCopy(dir);
  const test::SignalledRun r =
      test::runAndSignal(dir,
                         {test::app("semvs-simulate"), "--scene", scene, "--focus-sweep",
                          "4.5e-3:5.5e-3:2e-6", "--out", dir + "/sweep"},
                         "semvs-simulate: ", [](pid_t pid) {
                           kill(pid, SIGINT);
                           test::waitUntilTaken(pid, SIGINT);
                           const pid_t other = fork();
                           if (other == 0) _exit(kill(pid, SIGINT) == 0 ? 0 : 1);
                           int status = 0;
                           waitpid(other, &status, 0);
                         });
  ASSERT_TRUE(r.exited) << r.err;
  EXPECT_EQ(r.exit_code, 130) << r.err;
  EXPECT_EQ(r.err.find("interrupted"), std::string::npos) << r.err;  // no unwinding, no line
  EXPECT_TRUE(temporaries(dir).empty()) << temporaries(dir).front();
}

}  // namespace
}  // namespace semvs
