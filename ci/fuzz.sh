#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz, clang, ASan + UBSan) and runs each for SECONDS
# (default 30) from its seed corpus, with every dictionary-free mutation libFuzzer makes.
# A crash, a sanitizer report or an exception other than splatpose::Error fails the run;
# the input that did it is left as build-fuzz/findings/<target>/crash-*.
#   ci/fuzz.sh [SECONDS] [TARGET...]   targets: transforms png ply safetensors model checkpoint colmap
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
seconds=${1:-30}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(transforms png ply safetensors model checkpoint colmap)

bash ci/install-deps.sh --fuzz
cmake -S . -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=Fuzz -DSPLATPOSE_FUZZ=ON \
      -DSPLATPOSE_BUILD_TESTS=OFF -DSPLATPOSE_BUILD_BENCH=OFF >/dev/null
cmake --build build-fuzz -j2 --target "${targets[@]/#/fuzz_}"

export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for t in "${targets[@]}"; do
  work=build-fuzz/corpus/$t findings=build-fuzz/findings/$t
  rm -rf "$findings"  # only this run's findings count: an earlier run's may be fixed since
  mkdir -p "$work" "$findings"
  echo "== fuzz_$t for ${seconds} s"
  # New inputs go to the build folder's corpus; the tracked seeds stay as they are.
  "build-fuzz/tests/fuzz/fuzz_$t" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=4096 \
      -artifact_prefix="$findings/" -print_final_stats=1 "$work" "tests/fuzz/corpus/$t" 2>&1 |
    grep -E "^(#[0-9]+[[:space:]]+DONE|stat::number_of_executed_units|stat::average_exec_per_sec|==[0-9]+==ERROR|SUMMARY|fuzz:)" || true
  found=$(find "$findings" -type f \( -name 'crash-*' -o -name 'leak-*' -o -name 'timeout-*' -o -name 'oom-*' \))
  if [ -n "$found" ]; then
    echo "fuzz: fuzz_$t found a failing input: $(echo "$found" | head -3 | tr '\n' ' ')" >&2
    exit 1
  fi
done
echo "== fuzzing passed"
