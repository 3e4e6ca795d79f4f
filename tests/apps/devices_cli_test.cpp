// --devices PLUGIN.so --device-config CONFIG.yaml on the tools that drive devices: every way the plugin can
// fail to load is one line on stderr naming the file, and exit 2, before anything moves.
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>

namespace semvs {
namespace {

std::string pluginPath(const std::string& name) {
  return std::string(SEMVS_BINARY_DIR) + "/tests/devices/plugins/" + name + ".so";
}

struct Case {
  std::string what, plugin, config, expected;
};

class DevicesCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory("DevicesCli");
    good_config_ = write("devices.yaml", "scene: " + test::dataPath("scenes/default.yaml") + "\n");
    refused_config_ = write("refused.yaml", "camera: 1\n");
  }
  std::string write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ + "/" + name) << text;
    return dir_ + "/" + name;
  }
  void expectRefused(const std::string& args, const std::string& expected) {
    for (const char* tool : {"semvs-servo", "semvs-autofocus"}) {
      const std::string line = "timeout 60 " + test::app(tool) + " --scene " +
                               test::dataPath("scenes/default.yaml") +
                               (tool == std::string("semvs-autofocus") ? " --method fit " : " ") + args;
      const test::CommandResult r = test::runCommand(line);
      EXPECT_EQ(r.exit_code, 2) << line << "\n" << r.err;
      EXPECT_EQ(test::lineCount(r.err), 1) << line << "\n" << r.err;
      EXPECT_NE(r.err.find(expected), std::string::npos) << line << "\nexpected: " << expected << "\n"
                                                         << r.err;
    }
  }
  std::string dir_, good_config_, refused_config_;
};

TEST_F(DevicesCli, MissingPluginFileIsUsage) {
  expectRefused("--devices " + dir_ + "/none.so --device-config " + good_config_, dir_ + "/none.so");
}

TEST_F(DevicesCli, FileThatIsNoLibraryIsUsage) {
  expectRefused("--devices " + good_config_ + " --device-config " + good_config_,
                good_config_ + ": cannot load the device plugin");
}

TEST_F(DevicesCli, LibraryThatIsNoPluginIsUsage) {
  const std::string p = pluginPath("semvs_test_no_plugin");
  expectRefused("--devices " + p + " --device-config " + good_config_, p + ": not a semvs device plugin");
}

TEST_F(DevicesCli, OtherPluginAbiIsUsage) {
  const std::string p = pluginPath("semvs_test_other_abi");
  expectRefused("--devices " + p + " --device-config " + good_config_, p + ": device plugin ABI version");
}

TEST_F(DevicesCli, RefusedConfigIsUsageNamingConfigAndPlugin) {
  const std::string p = pluginPath("semvs_test_sim_devices");
  expectRefused("--devices " + p + " --device-config " + refused_config_,
                refused_config_ + ": refused by " + p + ": invalid argument: key 'scene'");
}

TEST_F(DevicesCli, PluginWithoutConfigIsUsage) {
  expectRefused("--devices " + pluginPath("semvs_test_sim_devices"), "--device-config");
}

// What needs the simulator's truth is refused with a plugin: the servo's --plots, the autofocus's --motion.
TEST_F(DevicesCli, SimulatorOnlyOptionsAreUsageWithAPlugin) {
  const std::string devices =
      " --devices " + pluginPath("semvs_test_sim_devices") + " --device-config " + good_config_;
  const std::string scene = " --scene " + test::dataPath("scenes/default.yaml");
  for (const std::string& line : {test::app("semvs-servo") + scene + devices + " --plots " + dir_ + "/plots",
                                  test::app("semvs-autofocus") + scene + devices +
                                      " --method fit --motion sine:axis=z,max_speed=10e-6,period=20"}) {
    const test::CommandResult r = test::runCommand("timeout 60 " + line);
    EXPECT_EQ(r.exit_code, 2) << line << "\n" << r.err;
    EXPECT_EQ(test::lineCount(r.err), 1) << line << "\n" << r.err;
    EXPECT_NE(r.err.find("--devices"), std::string::npos) << r.err;
  }
}

}  // namespace
}  // namespace semvs
