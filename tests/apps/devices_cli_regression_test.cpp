// semvs-servo and semvs-autofocus with --devices: through the test plugin (the simulated pair in a shared
// library, tests/devices/plugins) they converge as they do on the simulated pair in process.
#include "test_support.hpp"

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

namespace semvs {
namespace {

class DevicesCliRegression : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory("DevicesCliRegression");
    config_ = dir_ + "/devices.yaml";
    std::ofstream(config_) << "scene: " << test::dataPath("scenes/default.yaml") << "\n";
  }
  std::string plugin() const {
    return std::string(SEMVS_BINARY_DIR) + "/tests/devices/plugins/semvs_test_sim_devices.so";
  }
  // Runs a tool on the default scene; the exit code, and its JSON summary in *json.
  int run(const std::string& tool, const std::string& args, nlohmann::json* json) {
    const std::string out = dir_ + "/" + tool + std::to_string(runs_++) + ".json";
    const test::CommandResult r =
        test::runCommand("timeout 600 " + test::app(tool) + " --scene " +
                         test::dataPath("scenes/default.yaml") + " --json " + out + " " + args);
    EXPECT_TRUE(r.err.empty() || r.exit_code == 0) << r.err;
    std::ifstream in(out);
    if (in) *json = nlohmann::json::parse(in, nullptr, false);
    return r.exit_code;
  }
  std::string viaPlugin() const { return " --devices " + plugin() + " --device-config " + config_; }
  std::string dir_, config_;
  int runs_ = 0;
};

void expectServoConverged(const nlohmann::json& j, const std::string& what) {
  ASSERT_TRUE(j.is_object()) << what;
  EXPECT_TRUE(j["converged"].get<bool>()) << what << ": " << j["stop_message"];
  const nlohmann::json& e = j["final_pose_error"];
  // The servo's acceptance tolerances (tests/control/servo_scenario.hpp).
  EXPECT_LE(std::abs(e["x_m"].get<double>()), 20e-9) << what;
  EXPECT_LE(std::abs(e["y_m"].get<double>()), 20e-9) << what;
  EXPECT_LE(std::abs(e["z_m"].get<double>()), 1e-6) << what;
  EXPECT_LE(std::abs(e["rx_deg"].get<double>()), 0.1) << what;
  EXPECT_LE(std::abs(e["ry_deg"].get<double>()), 0.1) << what;
  EXPECT_LE(std::abs(e["rz_deg"].get<double>()), 0.005) << what;
  // The estimate's predicted std on every DoF the finest rung drives (all six with the depth).
  for (const char* k : {"x_m", "y_m", "z_m", "rx_deg", "ry_deg", "rz_deg"})
    EXPECT_GT(j["final_pose_std"][k].get<double>(), 0) << what << ": final_pose_std." << k;
}

TEST_F(DevicesCliRegression, ServoThroughThePluginConvergesAsInProcess) {
  nlohmann::json local, plugged;
  ASSERT_EQ(run("semvs-servo", "", &local), 0);
  ASSERT_EQ(run("semvs-servo", viaPlugin(), &plugged), 0);
  expectServoConverged(local, "in process");
  expectServoConverged(plugged, "through the plugin");
  std::printf("servo: %d iterations in process, %d through the plugin\n", local["iterations"].get<int>(),
              plugged["iterations"].get<int>());
  EXPECT_NEAR(plugged["iterations"].get<int>(), local["iterations"].get<int>(),
              0.25 * local["iterations"].get<int>());
  // No simulator truth through a plugin: the summary says only what the devices report.
  EXPECT_FALSE(plugged.contains("final_true_focus_error_m"));
  EXPECT_TRUE(local.contains("final_true_focus_error_m"));
}

TEST_F(DevicesCliRegression, AutofocusThroughThePluginConvergesAsInProcess) {
  // In process the defocus is taken from the true focus, through a plugin from the current working distance
  // (the focus is unknown there): the starts differ by the sample's height at the initial pose (30 um). The
  // stage does not move, so both runs end near the same true focus, which the in-process run reports.
  const std::string args = "--method fit --initial-defocus 150e-6";
  nlohmann::json local, plugged;
  ASSERT_EQ(run("semvs-autofocus", args, &local), 0);
  ASSERT_EQ(run("semvs-autofocus", args + viaPlugin(), &plugged), 0);
  ASSERT_TRUE(local["converged"].get<bool>());
  ASSERT_TRUE(plugged["converged"].get<bool>());
  const double dof = local["dof_m"].get<double>();
  const double focus =
      local["final_working_distance_m"].get<double>() - local["final_focus_error_m"].get<double>();
  const double error = plugged["final_working_distance_m"].get<double>() - focus;
  std::printf("autofocus: in process %.3g DOF in %d frames, through the plugin %.3g DOF in %d frames\n",
              local["final_focus_error_m"].get<double>() / dof, local["frames_used"].get<int>(), error / dof,
              plugged["frames_used"].get<int>());
  EXPECT_LE(std::abs(local["final_focus_error_m"].get<double>()), 0.25 * dof);
  EXPECT_LE(std::abs(error), 0.25 * dof);
  EXPECT_FALSE(plugged.contains("final_focus_error_m"));
}

}  // namespace
}  // namespace semvs
