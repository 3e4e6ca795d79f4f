// Device plugins (devices/plugin.hpp): a plugin library opens the devices from its config and stays loaded
// while either device lives; every way loading can fail is one semvs::UsageError line naming the file.
#include "semvs/devices/plugin.hpp"
#include "semvs/io/usage_error.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <dlfcn.h>

#include <fstream>

namespace semvs {
namespace {

std::string pluginPath(const std::string& name) {
  return std::string(SEMVS_BINARY_DIR) + "/tests/devices/plugins/" + name + ".so";
}

std::string writeConfig(const std::string& dir, const std::string& text) {
  const std::string path = dir + "/devices.yaml";
  std::ofstream(path) << text;
  return path;
}

std::string defaultSceneConfig(const std::string& dir) {
  return writeConfig(dir, "scene: " + test::dataPath("scenes/default.yaml") + "\n");
}

// The message of the UsageError that loading throws ("" if it does not throw one).
std::string loadError(const std::string& plugin, const std::string& config) {
  try {
    loadDevicePlugin(plugin, config);
  } catch (const UsageError& e) {
    return e.what();
  }
  return "";
}

bool libraryLoaded(const std::string& path) {
  void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_NOLOAD);
  if (h) dlclose(h);
  return h != nullptr;
}

TEST(DevicePlugin, OpensTheSimulatedPairFromItsConfig) {
  const std::string dir = test::scratchDirectory("DevicePluginOpens");
  LoadedDevices d = loadDevicePlugin(pluginPath("semvs_test_sim_devices"), defaultSceneConfig(dir));
  EXPECT_EQ(d.plugin_name, "simulated devices");
  ASSERT_TRUE(d.stage && d.microscope);
  StagePose pose;
  ASSERT_TRUE(d.stage->getPose(&pose).isOk());
  // The scene's initial pose, to the stage's 1 nm resolution.
  EXPECT_NEAR(pose.x, 12e-6, 1e-9);
  EXPECT_NEAR(pose.rz_deg, 4.0, 1e-4);
  Frame frame;
  ASSERT_TRUE(d.microscope->acquire(&frame).isOk());
  EXPECT_EQ(frame.image.getWidth(), 1024u);
  EXPECT_EQ(frame.image.getHeight(), 768u);
  EXPECT_DOUBLE_EQ(d.microscope->workingDistance(), 5e-3);
}

TEST(DevicePlugin, LibraryStaysLoadedWhileEitherDeviceLivesAndIsUnloadedAfter) {
  const std::string dir = test::scratchDirectory("DevicePluginLifetime");
  const std::string plugin = pluginPath("semvs_test_sim_devices");
  ASSERT_FALSE(libraryLoaded(plugin));
  std::shared_ptr<Microscope> microscope;
  {
    LoadedDevices d = loadDevicePlugin(plugin, defaultSceneConfig(dir));
    microscope = d.microscope;
  }
  // The stage and the loader's struct are gone; the microscope (whose code is in the plugin) still works.
  EXPECT_TRUE(libraryLoaded(plugin));
  Frame frame;
  EXPECT_TRUE(microscope->acquire(&frame).isOk());
  microscope.reset();
  EXPECT_FALSE(libraryLoaded(plugin));
}

TEST(DevicePlugin, MissingFileIsOneLineNamingIt) {
  const std::string dir = test::scratchDirectory("DevicePluginMissing");
  const std::string missing = dir + "/no_such_plugin.so";
  const std::string e = loadError(missing, defaultSceneConfig(dir));
  EXPECT_NE(e.find(missing + ": device plugin file not found"), std::string::npos) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
}

TEST(DevicePlugin, FileThatIsNoSharedLibraryCannotBeLoaded) {
  const std::string dir = test::scratchDirectory("DevicePluginNotElf");
  const std::string config = defaultSceneConfig(dir);
  const std::string e = loadError(config, config);  // a YAML file where the plugin should be
  EXPECT_EQ(e.rfind(config + ": cannot load the device plugin: ", 0), 0u) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
}

TEST(DevicePlugin, LibraryWithoutTheEntryPointIsNotAPlugin) {
  const std::string dir = test::scratchDirectory("DevicePluginNoEntry");
  const std::string plugin = pluginPath("semvs_test_no_plugin");
  EXPECT_EQ(loadError(plugin, defaultSceneConfig(dir)),
            plugin + ": not a semvs device plugin (it defines no semvs_devices_plugin)");
}

TEST(DevicePlugin, OtherAbiVersionIsRefusedBeforeOpening) {
  const std::string dir = test::scratchDirectory("DevicePluginAbi");
  const std::string plugin = pluginPath("semvs_test_other_abi");
  EXPECT_EQ(loadError(plugin, defaultSceneConfig(dir)),
            plugin + ": device plugin ABI version " + std::to_string(SEMVS_DEVICES_ABI_VERSION + 1) +
                ", this semvs loads version " + std::to_string(SEMVS_DEVICES_ABI_VERSION) +
                " (rebuild the plugin against this semvs)");
}

TEST(DevicePlugin, ConfigThePluginRefusesNamesConfigPluginAndKey) {
  const std::string dir = test::scratchDirectory("DevicePluginRefused");
  const std::string plugin = pluginPath("semvs_test_sim_devices");
  const std::string config = writeConfig(dir, "scene_file: default.yaml\n");
  EXPECT_EQ(loadError(plugin, config),
            config + ": refused by " + plugin + ": invalid argument: key 'scene': expected the scene file");
}

TEST(DevicePlugin, ConfigThatIsNoYamlIsOneLineNamingIt) {
  const std::string dir = test::scratchDirectory("DevicePluginBadYaml");
  const std::string config = writeConfig(dir, "scene: [unclosed\n");
  const std::string e = loadError(pluginPath("semvs_test_sim_devices"), config);
  EXPECT_EQ(e.rfind(config + ": ", 0), 0u) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
}

TEST(DevicePlugin, MissingConfigIsOneLineNamingIt) {
  const std::string dir = test::scratchDirectory("DevicePluginNoConfig");
  const std::string e = loadError(pluginPath("semvs_test_sim_devices"), dir + "/none.yaml");
  EXPECT_NE(e.find(dir + "/none.yaml: device config file not found"), std::string::npos) << e;
}

}  // namespace
}  // namespace semvs
