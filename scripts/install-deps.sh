#!/usr/bin/env bash
# Installs, from Debian 12 packages only, everything semvs needs to build, test (sanitizers and fuzzing too)
# and benchmark.
# Idempotent: packages already present are left alone; safe to run as often as you like (as root).
set -euo pipefail

packages=(
  build-essential cmake ninja-build ccache pkg-config git clang-format
  libvisp-dev visp-images-data
  libeigen3-dev libopencv-dev libceres-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libyaml-cpp-dev libcli11-dev nlohmann-json3-dev
  # Device plugins over gRPC (semvs-device-server, examples/grpc-devices): libgrpc++-dev ships the gRPC CMake
  # config (gRPCConfig.cmake) and pkg-config files; protoc and its gRPC C++ plugin generate the stubs.
  libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc
  # The fuzz pass of scripts/test.sh: clang with libFuzzer and its sanitizer run-times, libomp because ViSP's
  # CMake config adds -fopenmp to every consumer, llvm for llvm-symbolizer (named stacks in reports).
  clang libclang-rt-14-dev libomp-14-dev llvm
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages already installed"
  exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
  SUDO=sudo
else
  SUDO=
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
echo "install-deps: done"
