#include "semvs/devices/plugin.hpp"

#include "semvs/io/input_file.hpp"
#include "semvs/io/usage_error.hpp"
#include "semvs/io/yaml_document.hpp"

#include <dlfcn.h>

#include <exception>
#include <filesystem>

namespace semvs {
namespace {

// The library handle; dlclose'd when the last device holding it is gone.
std::shared_ptr<void> openLibrary(const std::string& path) {
  try {
    checkInputFile(path, static_cast<std::uintmax_t>(-1), "device plugin");
  } catch (const Error& e) {
    throw UsageError(e.what());
  }
  // dlopen searches the library path for a bare name; the user named a file.
  const std::string file = path.find('/') == std::string::npos ? "./" + path : path;
  dlerror();
  void* handle = dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) {
    const char* why = dlerror();
    throw UsageError(path + ": cannot load the device plugin: " + (why ? why : "dlopen failed"));
  }
  return std::shared_ptr<void>(handle, [](void* h) { dlclose(h); });
}

const DevicePluginV1& entryPoint(void* handle, const std::string& path) {
  dlerror();
  void* symbol = dlsym(handle, SEMVS_DEVICES_ENTRY_POINT);
  if (!symbol)
    throw UsageError(path + ": not a semvs device plugin (it defines no " SEMVS_DEVICES_ENTRY_POINT ")");
  const auto fn = reinterpret_cast<semvs_devices_plugin_fn>(symbol);
  const DevicePluginV1* plugin = fn();
  if (!plugin) throw UsageError(path + ": not a semvs device plugin (its entry point returned nothing)");
  // Only the first two fields are read before the versions are known to agree.
  if (plugin->abi_version != SEMVS_DEVICES_ABI_VERSION)
    throw UsageError(path + ": device plugin ABI version " + std::to_string(plugin->abi_version) +
                     ", this semvs loads version " + std::to_string(SEMVS_DEVICES_ABI_VERSION) +
                     " (rebuild the plugin against this semvs)");
  if (plugin->cxx_abi != SEMVS_DEVICES_CXX_ABI)
    throw UsageError(path + ": device plugin built with C++ ABI " + std::to_string(plugin->cxx_abi) +
                     ", this semvs uses " + std::to_string(SEMVS_DEVICES_CXX_ABI) +
                     " (rebuild it with the same compiler and standard library)");
  if (!plugin->open) throw UsageError(path + ": not a semvs device plugin (no open function)");
  return *plugin;
}

}  // namespace

YAML::Node readDeviceConfig(const std::string& path) {
  try {
    return loadSingleYamlDocument(readInputFile(path, kMaxTextFileBytes, "device config"), path);
  } catch (const YAML::Exception& e) {
    throw UsageError(path + ": not valid YAML (" + yamlErrorText(e) + ")");
  } catch (const UsageError&) {
    throw;
  } catch (const Error& e) {
    throw UsageError(e.what());
  }
}

namespace {

// A shared_ptr to the device that also owns the library: the device goes first, then the library.
template <class Device>
std::shared_ptr<Device> holdingLibrary(std::shared_ptr<Device> device, std::shared_ptr<void> library) {
  struct Holder {
    std::shared_ptr<void> library;  // declared first: destroyed last
    std::shared_ptr<Device> device;
  };
  auto holder = std::make_shared<Holder>(Holder{std::move(library), std::move(device)});
  Device* raw = holder->device.get();
  return std::shared_ptr<Device>(std::move(holder), raw);
}

}  // namespace

LoadedDevices loadDevicePlugin(const std::string& plugin_path, const std::string& config_path) {
  std::shared_ptr<void> library = openLibrary(plugin_path);
  const DevicePluginV1& plugin = entryPoint(library.get(), plugin_path);
  const YAML::Node config = readDeviceConfig(config_path);
  const std::string refused = config_path + ": refused by " + plugin_path + ": ";
  DevicePair pair;
  Status st;
  try {
    st = plugin.open(config, config_path, &pair);
  } catch (const std::exception& e) {
    throw UsageError(refused + e.what());
  } catch (...) {
    throw UsageError(refused + "the plugin threw an unknown exception");
  }
  if (!st) throw UsageError(refused + st.toString());
  if (!pair.stage || !pair.microscope)
    throw UsageError(refused + "the plugin answered ok without " + (pair.stage ? "a microscope" : "a stage"));
  LoadedDevices out;
  out.plugin_name = plugin.name ? plugin.name : std::filesystem::path(plugin_path).filename().string();
  out.stage = holdingLibrary(std::move(pair.stage), library);
  out.microscope = holdingLibrary(std::move(pair.microscope), std::move(library));
  return out;
}

}  // namespace semvs
