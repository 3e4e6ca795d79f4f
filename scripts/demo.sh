#!/usr/bin/env bash
# The main job: installs what is missing, builds, and runs hybrid 6-DoF visual servoing on the default scene
# (the simulated SEM at 1000x, the sample on the simulated SmarPod), then a focus sweep of the same scene.
# Outputs go to ./out/demo: servo.json, servo.csv and plots in servo/ (error and velocity per DoF,
# I - I* at the start and the end); the sweep's frames, CSV and sharpness plot in sweep/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
out=out/demo
mkdir -p "$out"
scene=data/scenes/default.yaml
./build/apps/semvs-servo --scene "$scene" --json "$out/servo.json" --log "$out/servo.csv" --plots "$out/servo"
echo "demo: servo summary in $out/servo.json, plots in $out/servo/"
# A focus sweep of +-200 um around the focus plane (working distance 5 mm), 8 um steps.
./build/apps/semvs-simulate --scene "$scene" --focus-sweep 4.8e-3:5.2e-3:8e-6 --out "$out/sweep"
echo "demo: sharpness curve in $out/sweep/sweep.png"
