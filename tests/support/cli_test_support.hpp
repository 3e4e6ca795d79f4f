#pragma once
// What the CLI tests (tests/apps) share beside test_support.hpp: the default scene copied where a test
// writes, a calib.yaml, the one-line error check, and a tool run that is signalled once it is under way.

#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "test_support.hpp"

#include <nlohmann/json.hpp>

#include <sys/types.h>
#include <functional>
#include <string>
#include <vector>

namespace semvs::test {

// A copy of data/scenes/default.yaml as DIR/NAME, its texture named by absolute path; returns its path.
std::string sceneCopy(const std::string& dir, const std::string& name = "scene.yaml");

// A calib.yaml at `path` of a `kind` camera for width x height frames: px, py (pixels per metre for the
// parallel model, pixels for the perspective one), the principal point at the frame's centre, rms 0.1 px.
// Returns `path`.
std::string writeCalibration(const std::string& path, CameraModelKind kind, unsigned width, unsigned height,
                             double px, double py);

// A stage.yaml at `path` with the stage base `cMf` (sem_from_stage_base) from `views` views. Returns `path`.
std::string writeStageCalibration(const std::string& path, const StagePose& cMf, int views);

// The tool ended with `code` and one line on stderr that contains `must_contain`; `context` (the arguments)
// is printed with a failure.
void expectOneLine(const CommandResult& r, int code, const std::string& must_contain,
                   const std::string& context = "");

// Two runs' JSON summaries equal but for the keys in `differing` and wall_time_s.
void expectSameSummaryBut(nlohmann::json a, nlohmann::json b, const std::vector<std::string>& differing);

// The last line of `text`, without its '\n'.
std::string lastLine(const std::string& text);

struct SignalledRun {
  bool exited = false;  // by exit(), not killed by a signal
  int exit_code = -1;
  std::string out, err;
};
// Starts the tool (argv[0] a path) with its streams in files under `dir`, waits until `ready` appears on its
// stdout or stderr, calls send(its pid), and waits for it to end (at most 5 minutes, then SIGKILL). With
// `own_group` the tool leads a process group of its own, as under timeout(1).
SignalledRun runAndSignal(const std::string& dir, const std::vector<std::string>& argv,
                          const std::string& ready, const std::function<void(pid_t)>& send,
                          bool own_group = false);
// The same, sending `signals` to the tool one right after the other, as kill(1) does.
SignalledRun runAndSignal(const std::string& dir, const std::vector<std::string>& argv,
                          const std::string& ready, const std::vector<int>& signals);
// The same, sending `sig` as timeout(1) does: to the tool, then to its process group, so the tool gets it
// twice. The second copy goes once the tool has taken the first (waitUntilTaken), the order in which the
// two do not merge into one.
SignalledRun runAndSignalAsTimeout(const std::string& dir, const std::vector<std::string>& argv,
                                   const std::string& ready, int sig);
// Waits (at most 10 s) until `sig` is no longer pending for the process `pid` (/proc/PID/status, ShdPnd).
void waitUntilTaken(pid_t pid, int sig);

}  // namespace semvs::test
