#!/usr/bin/env bash
# Configures and builds semvs in Release with ninja (into ./build unless SEMVS_BUILD_DIR says otherwise).
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${SEMVS_BUILD_DIR:-build}
jobs=${SEMVS_JOBS:-$(nproc)}
cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build "$build_dir" -j "$jobs"
