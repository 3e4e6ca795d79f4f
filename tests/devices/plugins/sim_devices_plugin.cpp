// A device plugin for the tests: the simulated SmarPod and SEM of a scene, built as a shared library and
// loaded like a lab's plugin. Config: `scene: FILE` (relative to the config file). Built three ways
// (tests/devices/plugins/CMakeLists.txt): as is; with SEMVS_TEST_PLUGIN_ABI set to another ABI version;
// with SEMVS_TEST_NO_ENTRY_POINT, a shared library that is no plugin.
#include "semvs/devices/plugin.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include <filesystem>

namespace {

[[maybe_unused]] semvs::Status openSimulated(const YAML::Node& config, const std::string& config_path,
                                             semvs::DevicePair* out) {
  if (!config.IsMap() || !config["scene"] || !config["scene"].IsScalar())
    return semvs::Status(semvs::StatusCode::kInvalidArgument, "key 'scene': expected the scene file");
  std::filesystem::path scene = config["scene"].as<std::string>();
  if (scene.is_relative()) scene = std::filesystem::path(config_path).parent_path() / scene;
  try {
    // One Simulation owns the clock, the stage and the SEM; each device keeps it alive (aliasing pointers).
    auto sim = std::make_shared<semvs::Simulation>(semvs::makeSimulation(semvs::loadScene(scene.string())));
    out->stage = std::shared_ptr<semvs::Stage>(sim, sim->stage.get());
    out->microscope = std::shared_ptr<semvs::Microscope>(sim, sim->sem.get());
  } catch (const semvs::Error& e) {
    return semvs::Status(semvs::StatusCode::kInvalidArgument, std::string("key 'scene': ") + e.what());
  }
  return semvs::Status::ok();
}

}  // namespace

#if defined(SEMVS_TEST_PLUGIN_ABI)
extern "C" __attribute__((visibility("default"))) const semvs::DevicePluginV1* semvs_devices_plugin() {
  static const semvs::DevicePluginV1 plugin{SEMVS_TEST_PLUGIN_ABI, SEMVS_DEVICES_CXX_ABI, "other abi",
                                            openSimulated};
  return &plugin;
}
#elif !defined(SEMVS_TEST_NO_ENTRY_POINT)
SEMVS_DEVICES_PLUGIN("simulated devices", openSimulated)
#else
// No entry point: a shared library that is not a plugin.
extern "C" __attribute__((visibility("default"))) int semvs_test_not_a_plugin() {
  return 1;
}
#endif
