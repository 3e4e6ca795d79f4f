#!/usr/bin/env bash
# The main job: installs what is missing, builds, and runs the demo on the default scene.
# Outputs go to ./out/demo (frames, CSV, JSON and PNG plots).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
out=out/demo
mkdir -p "$out"
scene=data/scenes/default.yaml
# A focus sweep of +-200 um around the focus plane (working distance 5 mm), 4 um steps.
./build/apps/semvs-simulate --scene "$scene" --focus-sweep 4.8e-3:5.2e-3:4e-6 --out "$out/sweep"
echo "demo: sharpness curve in $out/sweep/sweep.png, data in $out/sweep/sweep.csv"
