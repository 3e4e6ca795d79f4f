#pragma once
// --devices PLUGIN.so --device-config CONFIG.yaml for the tools that drive devices (docs/microscope.md,
// "Plugins"). Without them a tool uses the simulated pair of its --scene.

#include "semvs/devices/plugin.hpp"
#include "semvs/io/output_set.hpp"

#include <CLI/CLI.hpp>

#include <string>

namespace semvs::cli {

struct DeviceOptions {
  std::string plugin;  // --devices
  std::string config;  // --device-config
  bool fromPlugin() const { return !plugin.empty(); }
};

// Adds both options (each requires the other) and returns --devices, for the tool's own excludes().
CLI::Option* addDeviceOptions(CLI::App& app, DeviceOptions* options);

// The plugin's devices. Throws semvs::UsageError, one line naming the plugin or the config (exit 2).
LoadedDevices openDevices(const DeviceOptions& options);
// With --devices: the plugin and its config are inputs of `outputs` (no output may be one of them).
void declareDeviceInputs(OutputSet& outputs, const DeviceOptions& options);

}  // namespace semvs::cli
