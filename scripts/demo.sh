#!/usr/bin/env bash
# Installs what is missing, builds, and runs the main job on built-in data: range-
# bearing EKF-SLAM on the 2D simulator. Results land in out/sim2d/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build --target ekfslam_cli
./build/ekfslam sim2d --seed 1 --steps 2000 --out out/sim2d
