#pragma once
// Device plugins: a lab's Stage and Microscope in its own shared library. Every tool that drives devices
// takes `--devices PLUGIN.so --device-config CONFIG.yaml` (docs/microscope.md, "Plugins"); without them it
// uses the simulated pair of its --scene.
//
// A plugin defines one C entry point, semvs_devices_plugin(), best with SEMVS_DEVICES_PLUGIN below. It
// returns a static DevicePluginV1 whose first two fields are checked before anything else is touched: the
// plugin ABI version and the C++ ABI the plugin was compiled with. The host then hands the plugin's open()
// the parsed device config and gets both devices back.

#include "semvs/core/status.hpp"
#include "semvs/devices/microscope.hpp"
#include "semvs/devices/stage.hpp"

#include <yaml-cpp/yaml.h>

#include <memory>
#include <string>

// Bumped whenever Stage, Microscope, Frame, Status or DevicePluginV1 change in a way that breaks a compiled
// plugin (a virtual method added or reordered, a field of a struct that crosses the boundary).
#define SEMVS_DEVICES_ABI_VERSION 1
// The C++ ABI of the compiler (Itanium ABI version, libstdc++ string/list ABI): the devices are C++ objects,
// so host and plugin must agree on it.
#if defined(__GXX_ABI_VERSION) && defined(_GLIBCXX_USE_CXX11_ABI)
#define SEMVS_DEVICES_CXX_ABI (__GXX_ABI_VERSION * 10 + _GLIBCXX_USE_CXX11_ABI)
#elif defined(__GXX_ABI_VERSION)
#define SEMVS_DEVICES_CXX_ABI (__GXX_ABI_VERSION * 10)
#else
#define SEMVS_DEVICES_CXX_ABI 0
#endif
#define SEMVS_DEVICES_ENTRY_POINT "semvs_devices_plugin"

namespace semvs {

// What a plugin builds. Either device may share state with the other (a microscope that reads the stage):
// the host destroys them in any order, so such state is held by shared pointers inside the plugin.
struct DevicePair {
  std::shared_ptr<Stage> stage;
  std::shared_ptr<Microscope> microscope;
};

struct DevicePluginV1 {
  int abi_version;   // SEMVS_DEVICES_ABI_VERSION as the plugin was compiled
  int cxx_abi;       // SEMVS_DEVICES_CXX_ABI as the plugin was compiled
  const char* name;  // one word or two for messages ("simulated devices")
  // Opens both devices from the device config: `config` is the root of CONFIG.yaml (one document, no key
  // twice), `config_path` its file name, for messages and for files named relative to it. Returns kOk with
  // both devices set, or the reason the config is refused (one line naming the key; the tool prints
  // "CONFIG.yaml: refused by PLUGIN.so: REASON" and exits 2). Should not throw (a thrown exception is
  // reported the same way). Opening may block (connecting, referencing), closing is the devices' destructors.
  Status (*open)(const YAML::Node& config, const std::string& config_path, DevicePair* out);
};

// What the host keeps: the devices, which keep the plugin library loaded while either of them lives.
struct LoadedDevices {
  std::string plugin_name;  // DevicePluginV1::name
  std::shared_ptr<Stage> stage;
  std::shared_ptr<Microscope> microscope;
};

// Reads CONFIG.yaml as loadDevicePlugin does before the plugin sees it: a regular file within the text-file
// size limit (io/input_file.hpp), one YAML document, no key twice. Throws semvs::UsageError, one line naming
// the file.
YAML::Node readDeviceConfig(const std::string& config_path);

// Loads PLUGIN, checks it (entry point, ABI versions), parses CONFIG and opens the devices. Throws
// semvs::UsageError, one line naming the file: "PLUGIN: device plugin file not found", "PLUGIN: cannot load
// the device plugin: ...", "PLUGIN: not a semvs device plugin (no semvs_devices_plugin)", "PLUGIN: device
// plugin ABI version 2, this semvs loads version 1", "CONFIG: not valid YAML (line L, column C: ...)",
// "CONFIG: refused by PLUGIN: REASON".
LoadedDevices loadDevicePlugin(const std::string& plugin_path, const std::string& config_path);

}  // namespace semvs

extern "C" {
typedef const semvs::DevicePluginV1* (*semvs_devices_plugin_fn)();
}

// Defines the entry point of a plugin whose open function is `open_fn`.
#define SEMVS_DEVICES_PLUGIN(plugin_name, open_fn)                                                           \
  extern "C" __attribute__((visibility("default"))) const semvs::DevicePluginV1* semvs_devices_plugin() {    \
    static const semvs::DevicePluginV1 plugin{SEMVS_DEVICES_ABI_VERSION, SEMVS_DEVICES_CXX_ABI, plugin_name, \
                                              open_fn};                                                      \
    return &plugin;                                                                                          \
  }
