#!/usr/bin/env bash
# Small objects, as a user with a small rig brings them: `synth --preset tiny` (96 px,
# 40 references) per seed, `train` and `eval` with their default flags, and how many
# queries localised within 2 deg / 2 % of their true poses (metrics.json's
# localization.accuracy). Writes OUT/table.md; a seed whose training fails is a row
# saying why, and the script's status is then 1.
#   bash ci/tiny-seeds.sh OUT [SIZE|-] [SEEDS...]     SIZE: synth --size (- = the preset's 96)
# Uses build/splatpose (build it first: cmake --build build --target splatpose).
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 OUT [SIZE|-] [SEEDS...]" >&2; exit 2; }
out=$1
size=${2:--}
shift $(( $# > 1 ? 2 : 1 ))
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(1 2 3 4 5 6 7 8 9 10)
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
sp=${SPLATPOSE_BIN:-$repo/build/splatpose}
[ -x "$sp" ] || { echo "tiny-seeds: error: $sp not built" >&2; exit 1; }
mkdir -p "$out"
size_flags=()
[ "$size" = "-" ] || size_flags=(--size "$size")
field() { grep -m1 "\"$2\":" "$1" | sed -E 's/.*: *([0-9.eE+-]+|null).*/\1/'; }
rows=()
failed=0
for s in "${seeds[@]}"; do
  d=$out/seed$s
  rm -rf "$d"
  mkdir -p "$d"
  "$sp" --quiet synth --preset tiny ${size_flags[@]+"${size_flags[@]}"} --seed "$s" --out "$d/obj"
  if ! "$sp" train --data "$d/obj" --out "$d/model" > "$d/train.log" 2>&1; then
    rows+=("| $s | train failed: $(grep -m1 '^splatpose: error: ' "$d/train.log" || tail -n 1 "$d/train.log") | | | | |")
    failed=1
    continue
  fi
  start=$(date +%s)
  "$sp" eval --data "$d/obj" --model "$d/model" --out "$d/eval" > "$d/eval.log" 2>&1
  m=$d/eval/metrics.json
  rows+=("| $s | $(field "$m" within_2deg_2pct) | $(field "$m" median_rotation_deg) | $(field "$m" median_centre_pct) | $(field "$m" refined) of $(field "$m" num_images) | $(field "$m" localize) |")
done
{
  echo "| seed | within 2 deg / 2 % | median rotation deg | median centre % | refined | localise ms/query |"
  echo "|---|---|---|---|---|---|"
  printf '%s\n' "${rows[@]}"
} > "$out/table.md.tmp" && mv "$out/table.md.tmp" "$out/table.md"
cat "$out/table.md"
exit $failed
