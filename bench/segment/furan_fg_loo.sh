#!/usr/bin/env bash
# Leave-one-slice-out measurement of the supervised foreground model (grainbreak fg-train +
# segment --fg-model) on the furan-sand-ct crop: to score slice k (0..2), train only on the
# hand masks of the other two annotated slices, segment the whole crop with that model and
# score slice k against its hand mask (grainbreak score --slice semantics, masks cropped to
# y, x = 160:352). Prints the author's Otsu masks' foreground accuracy on the same pixels (the
# bar), training and segmentation wall times, and the load average.
#
#   bench/segment/furan_fg_loo.sh [DATA_DIR]     # default ../shared/data/furan-sand-ct
#
# Env: OUT, CARGO_TARGET_DIR, TRAIN_OPTS (extra fg-train options), SEG_OPTS (extra segment
# options). Run timed under the shared lock: flock /tmp/bench.lock bench/segment/furan_fg_loo.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
DATA=${1:-$ROOT/../shared/data/furan-sand-ct}
OUT=${OUT:-$ROOT/bench/out/segment-furan-fg}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
CROP=$DATA/crop_gray_z0-96_y160-352_x160-352.tif
OTSU=$DATA/crop_otsu_z0-96_y160-352_x160-352_uint8_96x192x192.raw
[ -f "$CROP" ] || { echo "no $CROP" >&2; exit 1; }
if [ -z "${NO_BUILD:-}" ]; then cargo build --release -p grainbreak >&2; fi
BIN=$CARGO_TARGET_DIR/release/grainbreak
mkdir -p "$OUT"
echo "load: $(uptime)"
mask() { echo "$DATA/full_slices/masks_gt_CT00$(($1 + 1)).png"; }
printf '%5s %8s %7s %7s %8s %7s %6s %6s %7s %7s %7s\n' z otsu_acc fg_acc ari mean_iou sa50 n_pred n_gt train_s seg_s nodes
for k in 0 1 2; do
  args=()
  for j in 0 1 2; do
    [ "$j" = "$k" ] || args+=(--mask "$j=$(mask "$j")")
  done
  # shellcheck disable=SC2086
  tr=$("$BIN" fg-train "$CROP" "${args[@]}" --mask-crop 160:352,160:352 --out "$OUT/model_loo$k.json" --json ${TRAIN_OPTS:-})
  t0=$(date +%s.%N)
  # shellcheck disable=SC2086
  "$BIN" segment "$CROP" --fg-model "$OUT/model_loo$k.json" --out "$OUT/labels_loo$k.tif" --json ${SEG_OPTS:-} > "$OUT/summary_loo$k.json"
  t1=$(date +%s.%N)
  otsu=$("$BIN" score "$OTSU" "$(mask "$k")" --shape 96x192x192 --dtype u8 --slice "$k" --gt-crop 160:352,160:352 --json | jq .foreground_accuracy)
  "$BIN" score "$OUT/labels_loo$k.tif" "$(mask "$k")" --slice "$k" --gt-crop 160:352,160:352 --json > "$OUT/score_loo$k.json"
  jq -r --arg o "$otsu" --arg tr "$(jq .train_s <<< "$tr")" --arg nodes "$(jq .n_nodes <<< "$tr")" \
    --arg seg "$(echo "$t1 - $t0" | bc)" \
    '[.slice, ($o|tonumber), .foreground_accuracy, .ari, .mean_iou, .sa50, .n_pred, .n_gt, ($tr|tonumber), ($seg|tonumber), $nodes] | @tsv' "$OUT/score_loo$k.json" |
    while IFS=$'\t' read -r z o a ari iou sa np ng trs sgs nn; do
      printf '%5s %8.4f %7.4f %7.4f %8.4f %7.4f %6s %6s %7.2f %7.2f %7s\n' "$z" "$o" "$a" "$ari" "$iou" "$sa" "$np" "$ng" "$trs" "$sgs" "$nn"
    done
done
echo "load: $(uptime)"
