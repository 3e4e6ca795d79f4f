#include "devices.hpp"

#include "cli.hpp"

namespace semvs::cli {

CLI::Option* addDeviceOptions(CLI::App& app, DeviceOptions* options) {
  CLI::Option* plugin =
      app.add_option(
             "--devices", options->plugin,
             "device plugin (a shared library with the lab's Stage and Microscope, docs/microscope.md); "
             "default: the simulated pair of --scene")
          ->check(inputFile("device plugin"));
  CLI::Option* config =
      app.add_option("--device-config", options->config, "the device plugin's configuration (YAML)")
          ->check(inputFile("device config"));
  plugin->needs(config);
  config->needs(plugin);
  return plugin;
}

LoadedDevices openDevices(const DeviceOptions& options) {
  return loadDevicePlugin(options.plugin, options.config);
}

void declareDeviceInputs(OutputSet& outputs, const DeviceOptions& options) {
  if (!options.fromPlugin()) return;
  outputs.addInput(options.plugin, "--devices");
  outputs.addInput(options.config, "--device-config");
}

}  // namespace semvs::cli
