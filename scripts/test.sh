#!/usr/bin/env bash
# The whole test suite: installs what is missing, builds, and runs every ctest test (labels unit,
# regression, slow). Extra arguments go to ctest (e.g. -L unit).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
build_dir=${SEMVS_BUILD_DIR:-build}
ctest --test-dir "$build_dir" --output-on-failure -j "${SEMVS_JOBS:-$(nproc)}" --timeout 1500 "$@"
