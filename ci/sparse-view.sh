#!/usr/bin/env bash
# The sparse-view study (paper, section 4.5): train on 20/40/60/80/100 % of the reference
# views (train --ref-fraction, seeded) and evaluate each model; writes OUT/table.md.
#   bash ci/sparse-view.sh OBJ OUT [extra train flags...]
# Uses build/splatpose (build it first: cmake --build build --target splatpose).
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: $0 OBJ OUT [train flags...]" >&2; exit 2; }
obj=$1 out=$2
shift 2
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
sp=${SPLATPOSE_BIN:-$repo/build/splatpose}
[ -x "$sp" ] || { echo "sparse-view: error: $sp not built" >&2; exit 1; }
mkdir -p "$out"
field() { grep -m1 "\"$2\":" "$1" | sed -E 's/.*: *([0-9.eE+-]+|null).*/\1/'; }
rows=()
failed=0
interrupted=0
trap 'interrupted=1' INT  # Ctrl-C: train checkpoints and exits; then the study stops too
for f in 0.2 0.4 0.6 0.8 1.0; do
  pct=$(awk "BEGIN{print int($f*100+0.5)}")
  # A fraction too sparse to train (SfM finds too few points) is a row of the study, not
  # the end of it: the table says why, and the script's status says that one failed.
  if ! "$sp" train --data "$obj" --out "$out/model_$pct" --ref-fraction "$f" "$@" 2>&1 | tee -i "$out/train_$pct.log"; then
    # Interrupted (the trap, or train's own last line when SIGINT reached only train):
    # stop the study, the checkpoint is there for --resume.
    if [ "$interrupted" -ne 0 ] || tail -n 1 "$out/train_$pct.log" | grep -q 'interrupted'; then
      echo "sparse-view: interrupted" >&2
      exit 130
    fi
    why=$(grep -m1 '^splatpose: error: ' "$out/train_$pct.log" || tail -n 1 "$out/train_$pct.log")
    rows+=("| $pct % | train failed: $(echo "$why" | sed 's/^splatpose: error: //' | head -c 200 | tr '|' '/') | | |")
    failed=$((failed + 1))
    continue
  fi
  [ "$interrupted" -eq 0 ] || { echo "sparse-view: interrupted" >&2; exit 130; }
  "$sp" eval --data "$obj" --model "$out/model_$pct" --out "$out/eval_$pct"
  m=$out/eval_$pct/metrics.json
  rows+=("| $pct % | $(field "$m" image_auroc) | $(field "$m" pixel_auroc) | $(field "$m" aupro) |")
done
{
  echo "| references | image AUROC | pixel AUROC | AUPRO |"
  echo "|---|---|---|---|"
  printf '%s\n' "${rows[@]}"
} > "$out/table.md.tmp" && mv "$out/table.md.tmp" "$out/table.md"
cat "$out/table.md"
[ "$failed" -eq 0 ] || { echo "sparse-view: error: $failed of 5 fractions failed to train (see $out/table.md)" >&2; exit 1; }
