// Devices over gRPC: semvs-device-server serves the simulated pair, examples/grpc-devices (built out of tree
// against the installed package) is the plugin. semvs-servo and semvs-autofocus through it converge as they
// do in process, also with 20 ms added to every call; killing the server mid-run stops the servo's stage
// command stream with a communication failure within one frame time.
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/plugin.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include "semvs/devices/forwarding_stage.hpp"
#include "test_support.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <mutex>
#include <regex>
#include <sstream>
#include <thread>

extern char** environ;

namespace semvs {
namespace {

#ifndef SEMVS_NO_GRPC

using WallClock = std::chrono::steady_clock;

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

double seconds(WallClock::time_point a, WallClock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// Starts a program with stdout and stderr into `log`; its pid (-1 if it could not be started).
pid_t spawnLogged(std::vector<std::string> args, const std::string& log) {
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return rc == 0 ? pid : -1;
}

// semvs-device-server on a free port, stopped (SIGTERM) when the test is done with it.
class DeviceServer {
 public:
  DeviceServer(const std::string& dir, const std::string& scene, double latency_ms) {
    log_ = dir + "/server.log";
    pid_ = spawnLogged({test::app("semvs-device-server"), "--scene", scene, "--address", "127.0.0.1:0",
                        "--latency-ms", std::to_string(latency_ms)},
                       log_);
    // It prints "listening on 127.0.0.1:PORT" once it serves.
    const std::regex listening("listening on (127\\.0\\.0\\.1:[0-9]+)");
    for (int i = 0; i < 200 && pid_ > 0 && address_.empty(); ++i) {
      std::smatch m;
      const std::string text = slurp(log_);
      if (std::regex_search(text, m, listening))
        address_ = m[1];
      else
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  ~DeviceServer() {
    if (pid_ > 0) {
      ::kill(pid_, SIGTERM);
      waitpid(pid_, nullptr, 0);
    }
  }
  const std::string& address() const { return address_; }
  std::string log() const { return slurp(log_); }
  // SIGKILL: the server dies at once, as on a crash or a power cut of its PC.
  void kill() {
    ::kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }

 private:
  pid_t pid_ = -1;
  std::string log_, address_;
};

std::string scenePath() {
  return test::dataPath("scenes/default.yaml");
}

class GrpcDevices : public ::testing::Test {
 protected:
  // The example plugin, built against the installed package (once; later calls find it up to date).
  static void SetUpTestSuite() {
    const test::CommandResult r = test::runCommand(SEMVS_GRPC_BUILD_EXAMPLE);
    build_ok_ = r.exit_code == 0;
    build_log_ = r.out + r.err;
  }
  void SetUp() override {
    ASSERT_TRUE(build_ok_) << "building examples/grpc-devices against the installed package failed:\n"
                           << build_log_;
    dir_ = test::scratchDirectory("GrpcDevices");
  }
  // A device config for the server at `address`.
  std::string config(const DeviceServer& server) {
    const std::string path = dir_ + "/grpc.yaml";
    std::ofstream(path) << "address: " << server.address() << "\ndeadline_s: 2\n";
    return path;
  }
  // Runs a tool, returning its exit code, its JSON summary and its stderr.
  int run(const std::string& tool, const std::string& args, nlohmann::json* json, std::string* err) {
    const std::string out = dir_ + "/" + tool + std::to_string(runs_++) + ".json";
    const test::CommandResult r = test::runCommand("timeout 600 " + test::app(tool) + " --scene " +
                                                   scenePath() + " --json " + out + " " + args);
    *err = r.err;
    std::ifstream in(out);
    if (in) *json = nlohmann::json::parse(in, nullptr, false);
    return r.exit_code;
  }
  void expectServoConverges(const nlohmann::json& j, const std::string& what) {
    ASSERT_TRUE(j.is_object()) << what;
    EXPECT_TRUE(j["converged"].get<bool>()) << what << ": " << j["stop_message"];
    const nlohmann::json& e = j["final_pose_error"];
    // The acceptance tolerances of the servo (tests/control/servo_scenario.hpp).
    EXPECT_LE(std::abs(e["x_m"].get<double>()), 20e-9) << what;
    EXPECT_LE(std::abs(e["y_m"].get<double>()), 20e-9) << what;
    EXPECT_LE(std::abs(e["z_m"].get<double>()), 1e-6) << what;
    EXPECT_LE(std::abs(e["rx_deg"].get<double>()), 0.1) << what;
    EXPECT_LE(std::abs(e["ry_deg"].get<double>()), 0.1) << what;
    EXPECT_LE(std::abs(e["rz_deg"].get<double>()), 0.005) << what;
  }
  void servoThroughServer(double latency_ms) {
    nlohmann::json local, remote;
    std::string err;
    ASSERT_EQ(run("semvs-servo", "", &local, &err), 0) << err;
    expectServoConverges(local, "in process");
    DeviceServer server(dir_, scenePath(), latency_ms);
    ASSERT_FALSE(server.address().empty()) << server.log();
    const auto t0 = WallClock::now();
    const int rc = run("semvs-servo",
                       "--devices " + std::string(SEMVS_GRPC_PLUGIN) + " --device-config " + config(server),
                       &remote, &err);
    std::printf("servo over gRPC (+%g ms a call): %d iterations in %.1f s wall; in process %d iterations\n",
                latency_ms, remote.value("iterations", -1), seconds(t0, WallClock::now()),
                local.value("iterations", -1));
    ASSERT_EQ(rc, 0) << err;
    expectServoConverges(remote, "over gRPC");
    // The same servo on the same simulated devices: the run differs only by the server's earlier move to the
    // desired pose, so it takes about as many iterations.
    EXPECT_NEAR(remote["iterations"].get<int>(), local["iterations"].get<int>(),
                0.25 * local["iterations"].get<int>());
  }
  void autofocusThroughServer(double latency_ms) {
    // In process the defocus is taken from the true focus, through a plugin from the current working distance
    // (the focus is unknown there): the starts differ by the sample's height at the initial pose (30 um). The
    // stage does not move, so both runs end near the same true focus, which the in-process run reports.
    const std::string args = "--method fit --initial-defocus 150e-6";
    nlohmann::json local, remote;
    std::string err;
    ASSERT_EQ(run("semvs-autofocus", args, &local, &err), 0) << err;
    ASSERT_TRUE(local["converged"].get<bool>());
    const double dof = local["dof_m"].get<double>();
    const double focus =
        local["final_working_distance_m"].get<double>() - local["final_focus_error_m"].get<double>();
    DeviceServer server(dir_, scenePath(), latency_ms);
    ASSERT_FALSE(server.address().empty()) << server.log();
    ASSERT_EQ(
        run("semvs-autofocus",
            args + " --devices " + SEMVS_GRPC_PLUGIN + " --device-config " + config(server), &remote, &err),
        0)
        << err;
    ASSERT_TRUE(remote["converged"].get<bool>());
    const double wd = remote["final_working_distance_m"].get<double>();
    std::printf(
        "autofocus over gRPC (+%g ms a call): %d frames, error %.3g DOF; in process %d frames, %.3g DOF\n",
        latency_ms, remote["frames_used"].get<int>(), (wd - focus) / dof, local["frames_used"].get<int>(),
        local["final_focus_error_m"].get<double>() / dof);
    // As in process: within a quarter of the depth of field of the sample's focus.
    EXPECT_LE(std::abs(wd - focus), 0.25 * dof);
    EXPECT_LE(std::abs(local["final_focus_error_m"].get<double>()), 0.25 * dof);
  }

  std::string dir_;
  int runs_ = 0;
  static bool build_ok_;
  static std::string build_log_;
};
bool GrpcDevices::build_ok_ = false;
std::string GrpcDevices::build_log_;

TEST_F(GrpcDevices, ServoConvergesAsInProcess) {
  servoThroughServer(0);
}

TEST_F(GrpcDevices, ServoConvergesWith20msAddedToEveryCall) {
  servoThroughServer(20);
}

TEST_F(GrpcDevices, AutofocusConvergesAsInProcess) {
  autofocusThroughServer(0);
}

TEST_F(GrpcDevices, AutofocusConvergesWith20msAddedToEveryCall) {
  autofocusThroughServer(20);
}

// Records when each velocity command was sent and whether the stage took it.
class RecordingStage : public ForwardingStage {
 public:
  explicit RecordingStage(Stage& inner) : ForwardingStage(inner) {}
  struct Command {
    WallClock::time_point sent;
    bool accepted;
  };
  std::vector<Command> commands() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return commands_;
  }
  Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied = nullptr) override {
    const auto sent = WallClock::now();
    const Status st = inner_.setVelocity(twist, frame, applied);
    std::lock_guard<std::mutex> lock(mutex_);
    commands_.push_back({sent, st.isOk()});
    return st;
  }

 private:
  mutable std::mutex mutex_;
  std::vector<Command> commands_;
};

// The servo of semvs-servo, in this process, through the gRPC plugin; the server is killed from another
// thread while the loop runs (in the middle of whatever call is in flight).
TEST_F(GrpcDevices, KillingTheServerStopsTheCommandStreamWithinOneFrameTime) {
  DeviceServer server(dir_, scenePath(), 0);
  ASSERT_FALSE(server.address().empty()) << server.log();
  LoadedDevices devices = loadDevicePlugin(SEMVS_GRPC_PLUGIN, config(server));
  const Scene scene = loadScene(scenePath());
  Microscope& sem = *devices.microscope;
  RecordingStage stage(*devices.stage);
  ASSERT_TRUE(stage.move(scene.stage.desired_pose).isOk());
  HybridServoOptions options;
  const vpHomogeneousMatrix cMf = semFromStageBase(scene.sem.working_distance);
  DesiredView desired;
  ASSERT_TRUE(acquireDesired(sem, options, 8, cMf * platformFromPose(scene.stage.desired_pose, stage.pivot()),
                             &desired)
                  .isOk());
  ASSERT_TRUE(stage.move(scene.stage.initial_pose).isOk());
  const double frame_time = sem.frameTime();
  CameraModel camera;  // the scene's parallel camera, for the remote microscope's frames
  camera.px = scene.sem.pxPerMetre(), camera.py = scene.sem.pyPerMetre();
  camera.u0 = (sem.width() - 1) / 2.0, camera.v0 = (sem.height() - 1) / 2.0;
  camera.width = sem.width(), camera.height = sem.height();
  HybridServo servo(sem, stage, cMf, camera, beamModelFromSettings(scene.sem), options);
  servo.setDesired(desired);

  // Killed once the loop has sent 10 velocity commands, 30 ms after the 10th (the next call is then in
  // flight or about to be).
  std::atomic<bool> done{false};
  WallClock::time_point killed_at{};
  std::thread killer([&] {
    while (!done && stage.commands().size() < 10) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    if (done) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    killed_at = WallClock::now();
    server.kill();
  });
  const ServoSummary summary = servo.run();
  const auto returned_at = WallClock::now();
  done = true;
  killer.join();

  ASSERT_NE(killed_at, WallClock::time_point{})
      << "the servo stopped before the kill: " << summary.toString();
  EXPECT_FALSE(summary.converged);
  EXPECT_TRUE(summary.stop_reason == StopReason::kFrameFailure ||
              summary.stop_reason == StopReason::kStageFault)
      << summary.toString();
  EXPECT_NE(summary.message.find("communication failed"), std::string::npos) << summary.message;
  // No velocity command sent after the kill was taken, and the loop was out within one frame time.
  int accepted_after = 0;
  for (const RecordingStage::Command& c : stage.commands())
    accepted_after += c.sent > killed_at && c.accepted;
  EXPECT_EQ(accepted_after, 0);
  const double stop_delay = seconds(killed_at, returned_at);
  std::printf("killed after %zu commands; the servo returned %.1f ms later (frame time %.0f ms): %s\n",
              stage.commands().size(), 1e3 * stop_delay, 1e3 * frame_time, summary.message.c_str());
  EXPECT_LT(stop_delay, frame_time);
}

// The same through the tool: semvs-servo ends with exit 1 and a communication failure as its stop reason
// (in its JSON summary), soon after the server is killed mid-run, instead of waiting on a dead link.
TEST_F(GrpcDevices, ServoToolStopsWithACommunicationFailureWhenTheServerIsKilled) {
  DeviceServer server(dir_, scenePath(), 0);
  ASSERT_FALSE(server.address().empty()) << server.log();
  const std::string log = dir_ + "/servo.log", json = dir_ + "/servo.json";
  const pid_t servo = spawnLogged({test::app("semvs-servo"), "--scene", scenePath(), "--devices",
                                   SEMVS_GRPC_PLUGIN, "--device-config", config(server), "--json", json},
                                  log);
  ASSERT_GT(servo, 0);
  // Killed once the servo has printed its 10th iteration.
  bool running = false;
  for (int i = 0; i < 1200 && !running; ++i) {
    running = slurp(log).find("iter  10 ") != std::string::npos;
    if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(25));
  }
  ASSERT_TRUE(running) << slurp(log);
  const auto killed_at = WallClock::now();
  server.kill();
  int status = 0;
  pid_t done = 0;
  while ((done = waitpid(servo, &status, WNOHANG)) == 0 && seconds(killed_at, WallClock::now()) < 30)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  if (done == 0) ::kill(servo, SIGKILL), waitpid(servo, &status, 0);
  const double exit_delay = seconds(killed_at, WallClock::now());
  ASSERT_NE(done, 0) << "semvs-servo still ran 30 s after the server was killed";
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << slurp(log);
  const nlohmann::json j = nlohmann::json::parse(slurp(json), nullptr, false);
  ASSERT_TRUE(j.is_object()) << slurp(log);
  EXPECT_FALSE(j["converged"].get<bool>());
  const std::string reason = j["stop_reason"].get<std::string>();
  EXPECT_TRUE(reason == "frame failure" || reason == "stage fault") << reason;
  EXPECT_NE(j["stop_message"].get<std::string>().find("communication failed"), std::string::npos)
      << j["stop_message"];
  std::printf("semvs-servo exited %.0f ms after the kill: %s\n", 1e3 * exit_delay,
              j["stop_message"].get<std::string>().c_str());
}

#else

TEST(GrpcDevices, NeedsGrpc) {
  GTEST_SKIP() << "built without gRPC (scripts/install-deps.sh installs it)";
}

#endif

}  // namespace
}  // namespace semvs
