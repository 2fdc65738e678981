#!/usr/bin/env bash
# The test job: installs everything, builds with -Werror, runs the whole suite on the
# Vulkan device (lavapipe on a machine without a GPU) with the validation layer as a
# failure source, then again built with AddressSanitizer + UndefinedBehaviorSanitizer.
# Last, every file reader's libFuzzer target runs 30 s (ci/fuzz.sh).
#   SPLATPOSE_SKIP_SANITIZE=1  skip the sanitizer build (quicker local runs)
#   SPLATPOSE_SKIP_FUZZ=1      skip the fuzz targets
#   SPLATPOSE_TEST_ANY_DEVICE=1  let the loader pick the device instead of forcing lavapipe
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"

bash ci/install-deps.sh
bash ci/fetch-weights.sh

lvp=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
if [ "${SPLATPOSE_TEST_ANY_DEVICE:-0}" != 1 ] && [ -f "$lvp" ]; then
  export VK_DRIVER_FILES=$lvp  # tests are specified on lavapipe, 2 cores
fi

echo "== release build (-Werror)"
cmake -S . -B build-ci/release -G Ninja -DCMAKE_BUILD_TYPE=Release -DSPLATPOSE_WERROR=ON >/dev/null
cmake --build build-ci/release -j2
echo "== tests"
ctest --test-dir build-ci/release -j2 --output-on-failure --timeout 900

if [ "${SPLATPOSE_SKIP_SANITIZE:-0}" != 1 ]; then
  echo "== ASan + UBSan build"
  cmake -S . -B build-ci/sanitize -G Ninja -DCMAKE_BUILD_TYPE=Sanitize -DSPLATPOSE_WERROR=ON \
        -DSPLATPOSE_BUILD_BENCH=OFF >/dev/null
  cmake --build build-ci/sanitize -j2
  echo "== tests under ASan + UBSan"
  # Leaks inside the Vulkan driver's JIT are not ours: see ci/lsan.supp.
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1
  export LSAN_OPTIONS=suppressions=$repo/ci/lsan.supp:print_suppressions=0
  export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
  # Keep lavapipe mapped until exit so LeakSanitizer can name its frames and the
  # suppressions apply (engine/vk/context.cpp, sanitizer builds only).
  if [ -f "$lvp" ]; then
    export SPLATPOSE_PIN_LIBRARIES=$(sed -n 's/.*"library_path": *"\([^"]*\)".*/\1/p' "$lvp")
  fi
  ctest --test-dir build-ci/sanitize -j2 --output-on-failure --timeout 1800
fi
if [ "${SPLATPOSE_SKIP_FUZZ:-0}" != 1 ]; then
  bash ci/fuzz.sh 30
fi
echo "== all tests passed"
