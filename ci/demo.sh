#!/usr/bin/env bash
# The main job on the built-in default: install everything, build, make a synthetic
# object (MAD-Sim layout, 400 px, 210 references, 300 queries), train on it, evaluate,
# and print the metrics and where the results are.
# Sized for ~20 minutes on 2 CPU cores (lavapipe): 3DGS trains at 200 px for 5400
# iterations instead of the reference 15 000 at full size (see tests/bench/RESULTS.md; 5400
# instead of 3600 raised the image AUROC on all three seeds), and
# densifies every 200 iterations from 200 to 3000: the reference interval of 1000 would
# densify three times in so short a run (tests/bench/RESULTS.md has the results). The SH degree
# steps up every 250 iterations for the same reason: at the reference 1000 it would reach
# degree 3 only after 3000 of the 5400 iterations instead of after 750. Densification
# uses train's default statistic, AbsGS's (engine/train/README.md).
#   SPLATPOSE_DEMO_OUT         output folder (default out/demo)
#   SPLATPOSE_DEMO_SEED        object seed (default 1)
#   SPLATPOSE_DEMO_ITERATIONS  3DGS iterations (default 5400)
#   SPLATPOSE_DEMO_TRAIN_SIZE  3DGS image size (default 200)
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
out=${SPLATPOSE_DEMO_OUT:-out/demo}
seed=${SPLATPOSE_DEMO_SEED:-1}
iterations=${SPLATPOSE_DEMO_ITERATIONS:-5400}
train_size=${SPLATPOSE_DEMO_TRAIN_SIZE:-200}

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
stage train --data "$out/object" --out "$out/model" --size "$train_size" --iterations "$iterations" \
  --densify-from 200 --densify-interval 200 --densify-until 3000 --sh-interval 250 --seed "$seed"
stage eval --data "$out/object" --model "$out/model" --out "$out/eval"

echo
echo "Results under $repo/$out:"
echo "  synthetic object:   $out/object (contact sheet: $out/object/contact_sheet.png)"
echo "  trained model:      $out/model"
echo "  metrics:            $out/eval/metrics.json"
cat "$out/eval/metrics.json"
echo "  report:             $out/eval/report.html (ROC/PRO curves, worst cases)"
echo "  heat maps, overlays, masks, renders: $out/eval/{heatmaps,overlays,masks,renders}/"
