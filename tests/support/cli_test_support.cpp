#include "cli_test_support.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <chrono>
#include <sstream>
#include <thread>

namespace semvs::test {
namespace {

using Clock = std::chrono::steady_clock;

// Whether `sig` is pending for the whole process `pid` (ShdPnd, a hex mask, bit sig - 1).
bool pendingForProcess(pid_t pid, int sig) {
  std::istringstream status(readFile("/proc/" + std::to_string(pid) + "/status"));
  for (std::string line; std::getline(status, line);) {
    if (line.rfind("ShdPnd:", 0) != 0) continue;
    const unsigned long long mask = std::stoull(line.substr(7), nullptr, 16);
    return (mask >> (sig - 1)) & 1u;
  }
  return false;  // the process is gone
}

}  // namespace

std::string sceneCopy(const std::string& dir, const std::string& name) {
  std::string text = readFile(dataPath("scenes/default.yaml"));
  const std::string relative = "../textures/gold.png";
  text.replace(text.find(relative), relative.size(), dataPath("textures/gold.png"));
  writeFile(dir + "/" + name, text);
  return dir + "/" + name;
}

std::string writeCalibration(const std::string& path, CameraModelKind kind, unsigned width, unsigned height,
                             double px, double py) {
  CalibrationFile f;
  f.model = kind;
  f.width = width, f.height = height;
  f.px = px, f.py = py;
  f.u0 = (width - 1) / 2.0, f.v0 = (height - 1) / 2.0;
  f.rms_px = 0.1;
  saveCalibrationYaml(f, path);
  return path;
}

std::string writeStageCalibration(const std::string& path, const StagePose& cMf, int views) {
  StageCalibrationFile f;
  f.sem_from_stage_base = cMf;
  f.views = views;
  saveStageCalibration(f, path);
  return path;
}

void expectOneLine(const CommandResult& r, int code, const std::string& must_contain,
                   const std::string& context) {
  EXPECT_EQ(r.exit_code, code) << context << "\n" << r.err;
  EXPECT_EQ(lineCount(r.err), 1) << context << "\n" << r.err;
  EXPECT_NE(r.err.find(must_contain), std::string::npos) << "expected: " << must_contain << "\n"
                                                         << context << "\n"
                                                         << r.err;
}

void expectSameSummaryBut(nlohmann::json a, nlohmann::json b, const std::vector<std::string>& differing) {
  for (nlohmann::json* j : {&a, &b}) {
    for (const std::string& key : differing) j->erase(key);
    j->erase("wall_time_s");
  }
  EXPECT_EQ(a, b) << a.dump(1) << "\n" << b.dump(1);
}

std::string lastLine(const std::string& s) {
  const size_t end = s.size() && s.back() == '\n' ? s.size() - 1 : s.size();
  const size_t start = s.rfind('\n', end == 0 ? 0 : end - 1);
  return s.substr(start == std::string::npos ? 0 : start + 1,
                  end - (start == std::string::npos ? 0 : start + 1));
}

void waitUntilTaken(pid_t pid, int sig) {
  const auto deadline = Clock::now() + std::chrono::seconds(10);
  while (pendingForProcess(pid, sig) && Clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

SignalledRun runAndSignal(const std::string& dir, const std::vector<std::string>& argv_in,
                          const std::string& ready, const std::function<void(pid_t)>& send, bool own_group) {
  const std::string out_file = dir + "/stdout.txt", err_file = dir + "/stderr.txt";
  std::vector<char*> argv;
  for (const std::string& a : argv_in) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    if (own_group) setpgid(0, 0);
    const int o = ::open(out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(o, 1);
    dup2(e, 2);
    execv(argv[0], argv.data());
    _exit(127);
  }
  SignalledRun r;
  if (pid < 0) return r;
  if (own_group) setpgid(pid, pid);  // whichever of the two runs first
  const auto deadline = Clock::now() + std::chrono::minutes(5);
  int status = 0;
  bool ended = false;
  while (Clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) {  // ended before it was ready: the test fails on it
      ended = true;
      break;
    }
    if ((readFile(out_file) + readFile(err_file)).find(ready) != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (!ended) {
    send(pid);
    while (Clock::now() < deadline && waitpid(pid, &status, WNOHANG) != pid)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (Clock::now() >= deadline) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
    }
  }
  r.exited = WIFEXITED(status);
  r.exit_code = r.exited ? WEXITSTATUS(status) : -1;
  r.out = readFile(out_file);
  r.err = readFile(err_file);
  return r;
}

SignalledRun runAndSignal(const std::string& dir, const std::vector<std::string>& argv,
                          const std::string& ready, const std::vector<int>& signals) {
  return runAndSignal(dir, argv, ready, [&signals](pid_t pid) {
    for (int sig : signals) kill(pid, sig);
  });
}

SignalledRun runAndSignalAsTimeout(const std::string& dir, const std::vector<std::string>& argv,
                                   const std::string& ready, int sig) {
  return runAndSignal(
      dir, argv, ready,
      [sig](pid_t pid) {
        kill(pid, sig);
        waitUntilTaken(pid, sig);
        kill(-pid, sig);  // the group the tool leads
      },
      true);
}

}  // namespace semvs::test
