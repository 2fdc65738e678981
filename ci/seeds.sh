#!/usr/bin/env bash
# The main job over several seeds (detection quality is judged on three): runs ci/demo.sh
# once per seed (object and training seed alike) and writes OUT/table.md with each seed's
# metrics, per-query time and their mean.
#   bash ci/seeds.sh [OUT] [SEEDS...]      default: out/seeds, seeds 1 2 3
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${1:-out/seeds}
shift $(( $# > 0 ? 1 : 0 ))
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(1 2 3)
mkdir -p "$out"
field() { grep -m1 "\"$2\":" "$1" | sed -E 's/.*: *([0-9.eE+-]+|null).*/\1/'; }
rows=()
for s in "${seeds[@]}"; do
  SPLATPOSE_DEMO_SEED=$s SPLATPOSE_DEMO_OUT="$out/seed$s" bash "$repo/ci/demo.sh"
  m=$out/seed$s/eval/metrics.json
  rows+=("$s $(field "$m" image_auroc) $(field "$m" pixel_auroc) $(field "$m" aupro) $(field "$m" total)")
done
printf '%s\n' "${rows[@]}" | awk '
  BEGIN { print "| seed | image AUROC | pixel AUROC | AUPRO | ms per query |"; print "|---|---|---|---|---|" }
  { printf "| %s | %.3f | %.3f | %.3f | %.0f |\n", $1, $2, $3, $4, $5; for (i = 2; i <= 5; ++i) sum[i] += $i }
  END { printf "| mean | %.3f | %.3f | %.3f | %.0f |\n", sum[2] / NR, sum[3] / NR, sum[4] / NR, sum[5] / NR }
' > "$out/table.md.tmp" && mv "$out/table.md.tmp" "$out/table.md"
cat "$out/table.md"
