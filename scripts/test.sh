#!/usr/bin/env bash
# Installs what is missing, builds with warnings as errors, and runs every test;
# then the same tests under AddressSanitizer + UndefinedBehaviorSanitizer.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
jobs=$(nproc)

echo "== Release build, warnings as errors =="
cmake -S . -B build-ci -G Ninja -DCMAKE_BUILD_TYPE=Release -DEKFSLAM_WERROR=ON -DEKFSLAM_BUILD_MRPT_COMPARISON=OFF
cmake --build build-ci -j "$jobs"
(cd build-ci && ctest --output-on-failure -j "$jobs" --timeout 900 -LE sanitizer_subset)

echo "== ASan + UBSan build =="
cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DEKFSLAM_WERROR=ON \
  -DEKFSLAM_SANITIZE=ON -DEKFSLAM_BUILD_BENCH=OFF
cmake --build build-asan -j "$jobs"
# Tests labelled heavy (CMakeLists.txt) are left out here, ~10x slower under the
# sanitizers; their sanitizer_subset entries run each heavy code path once instead.
(cd build-asan && ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  ctest --output-on-failure -j "$jobs" --timeout 1800 -LE heavy)
