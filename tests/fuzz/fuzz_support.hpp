#pragma once
// Shared by the libFuzzer targets (tests/fuzz/NAME_fuzz.cpp). The loaders under test take a path, as the
// tools do: each input is written to a scratch file and loaded from there, so the fuzzed path is the one a
// user's file takes.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

namespace semvs::fuzz {

// A scratch directory of this process (libFuzzer's -jobs/-workers run several at once), in memory where the
// system has /dev/shm: a file written and read back per input is then not what sets the speed.
inline const std::filesystem::path& scratchDirectory() {
  static const std::filesystem::path dir = [] {
    std::error_code ec;
    const std::filesystem::path base = std::filesystem::is_directory("/dev/shm", ec)
                                           ? std::filesystem::path("/dev/shm")
                                           : std::filesystem::temp_directory_path();
    std::filesystem::path d = base / ("semvs-fuzz-" + std::to_string(static_cast<long>(::getpid())));
    std::filesystem::create_directories(d);
    return d;
  }();
  // Removed when the run ends normally; a crashing run leaves it for the post-mortem.
  static const struct Remover {
    ~Remover() {
      std::error_code ec;
      std::filesystem::remove_all(dir, ec);
    }
  } remover;
  return dir;
}

// Writes the input to `relative` under the scratch directory and returns its path.
inline std::string writeInput(const std::uint8_t* data, std::size_t size, const std::string& relative) {
  const std::filesystem::path path = scratchDirectory() / relative;
  std::filesystem::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path.string();
}

// A loader's refusal is one line that names the file (core/status.hpp): anything else is a finding, reported
// with the message before the trap.
inline void checkRefusal(const std::string& message, const std::string& path) {
  if (message.find(path) != std::string::npos && message.find_first_of("\n\r") == std::string::npos) return;
  std::fprintf(stderr, "fuzz: a refusal that is not one line naming %s: \"%s\"\n", path.c_str(),
               message.c_str());
  __builtin_trap();
}

}  // namespace semvs::fuzz
