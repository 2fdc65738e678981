#!/usr/bin/env bash
# The main job on the built-in default: install everything, build, make a synthetic
# object, train on it, evaluate, and print where the results are. Stages whose verb is
# not built yet are reported as such and skipped; nothing is faked.
#   SPLATPOSE_DEMO_OUT   output folder (default out/demo)
#   SPLATPOSE_DEMO_SEED  object seed (default 1)
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
out=${SPLATPOSE_DEMO_OUT:-out/demo}
seed=${SPLATPOSE_DEMO_SEED:-1}

bash ci/install-deps.sh
bash ci/fetch-weights.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSPLATPOSE_BUILD_TESTS=OFF >/dev/null
cmake --build build -j2 --target splatpose
sp=build/splatpose

built() { ! "$sp" --help | grep -E "^\s+$1\s" | grep -q "not implemented"; }
skipped=()
stage() {  # stage VERB ARGS...
  local verb=$1
  if built "$verb"; then
    echo "== splatpose $*"
    "$sp" "$@"
  else
    echo "== splatpose $verb: NOT BUILT YET, skipped"
    skipped+=("$verb")
  fi
}

mkdir -p "$out"
"$sp" devices
stage synth --preset madsim --size 400 --seed "$seed" --out "$out/object"
[ -d "$out/object" ] && "$sp" inspect --data "$out/object" --no-decode
stage train --data "$out/object" --out "$out/model"
stage eval --data "$out/object" --model "$out/model" --out "$out/eval"

echo
echo "Results under $repo/$out:"
[ -d "$out/object" ] && echo "  synthetic object:   $out/object (contact sheet: $out/object/contact_sheet.png)"
[ -d "$out/model" ] && echo "  trained model:      $out/model"
[ -f "$out/eval/metrics.json" ] && { echo "  metrics:            $out/eval/metrics.json"; cat "$out/eval/metrics.json"; }
if [ ${#skipped[@]} -gt 0 ]; then
  echo "Not built yet, so not run: ${skipped[*]} (see README, Status)."
fi
