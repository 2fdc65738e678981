#!/usr/bin/env bash
# The main job on the built-in default: install everything, build, make a synthetic
# object (MAD-Sim layout, 400 px, 210 references, 300 queries), train on it, evaluate,
# and print the metrics and where the results are.
# Sized for ~20 minutes on 2 CPU cores (lavapipe): train runs with its defaults, which on a
# CPU device are the quick preset: 3DGS at 200 px for 5400 iterations instead of the
# reference 15 000 at full size, densifying every 200 iterations from 200 to 3000 and
# stepping the SH degree up every 250 (the reference intervals of 1000 would densify three
# times and reach degree 3 only after 3000 iterations in so short a run), with AbsGS's
# densification statistic. tests/bench/RESULTS.md has the measurements behind each choice.
#   SPLATPOSE_DEMO_OUT         output folder (default out/demo)
#   SPLATPOSE_DEMO_SEED        object seed (default 1)
#   SPLATPOSE_DEMO_ITERATIONS  3DGS iterations (default: the preset's)
#   SPLATPOSE_DEMO_TRAIN_SIZE  3DGS image size (default: the preset's)
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
out=${SPLATPOSE_DEMO_OUT:-out/demo}
seed=${SPLATPOSE_DEMO_SEED:-1}
train_flags=()
[ -z "${SPLATPOSE_DEMO_ITERATIONS:-}" ] || train_flags+=(--iterations "$SPLATPOSE_DEMO_ITERATIONS")
[ -z "${SPLATPOSE_DEMO_TRAIN_SIZE:-}" ] || train_flags+=(--size "$SPLATPOSE_DEMO_TRAIN_SIZE")

bash ci/install-deps.sh
bash ci/fetch-weights.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSPLATPOSE_BUILD_TESTS=OFF >/dev/null
cmake --build build -j2 --target splatpose
sp=build/splatpose

stage() {  # stage VERB ARGS...
  echo "== splatpose $*"
  "$sp" "$@"
}

mkdir -p "$out"
"$sp" devices
stage synth --preset madsim --size 400 --seed "$seed" --out "$out/object"
"$sp" inspect --data "$out/object" --no-decode
stage train --data "$out/object" --out "$out/model" --seed "$seed" ${train_flags[@]+"${train_flags[@]}"}
stage eval --data "$out/object" --model "$out/model" --out "$out/eval"

echo
echo "Results under $repo/$out:"
echo "  synthetic object:   $out/object (contact sheet: $out/object/contact_sheet.png)"
echo "  trained model:      $out/model"
echo "  metrics:            $out/eval/metrics.json"
cat "$out/eval/metrics.json"
echo "  report:             $out/eval/report.html (ROC/PRO curves, worst cases)"
echo "  heat maps, overlays, masks, renders: $out/eval/{heatmaps,overlays,masks,renders}/"
