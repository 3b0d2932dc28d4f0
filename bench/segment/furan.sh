#!/usr/bin/env bash
# Real-sand quality bar of issue 3: segment the furan-sand-ct crop (96 x 192 x 192, z = CT001..096,
# y, x = 160:352 of the 512 x 512 slices) and score slices 0-2 against the hand-made masks of
# full_slices/ cropped to the same region (their connected components are the reference grains).
# Prints foreground accuracy and instance metrics per slice for each configuration, and the
# foreground accuracy of the author's Otsu masks on the same pixels (the bar to beat).
#
#   bench/segment/furan.sh [DATA_DIR]          # default ../shared/data/furan-sand-ct
#   CONFIGS="default|--iso-level 0.3" bench/segment/furan.sh
#
# Env: CONFIGS ('|'-separated option sets; "default" = no option), OUT, CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
DATA=${1:-$ROOT/../shared/data/furan-sand-ct}
OUT=${OUT:-$ROOT/bench/out/segment-furan}
CONFIGS=${CONFIGS:-"default|--iso-level 0.4"}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
CROP=$DATA/crop_gray_z0-96_y160-352_x160-352.tif
OTSU=$DATA/crop_otsu_z0-96_y160-352_x160-352_uint8_96x192x192.raw
[ -f "$CROP" ] || { echo "no $CROP" >&2; exit 1; }
cargo build --release -p grainbreak >&2
BIN=$CARGO_TARGET_DIR/release/grainbreak
mkdir -p "$OUT"
echo "load: $(uptime)"

score_row() { # label file, extra score args...
  local lab=$1; shift
  for z in 0 1 2; do
    "$BIN" score "$lab" "$DATA/full_slices/masks_gt_CT00$((z + 1)).png" --slice "$z" \
      --gt-crop 160:352,160:352 --json "$@"
  done
}

printf '%-34s %5s %7s %7s %7s %7s %6s %6s %6s\n' config z fg_acc ari mean_iou sa50 n_pred n_gt n_grains
# The author's Otsu masks: foreground accuracy only (one binary mask, no instances).
score_row "$OTSU" --shape 96x192x192 --dtype u8 | jq -r --arg c "author's Otsu masks" \
  '[$c, .slice, .foreground_accuracy] | @tsv' |
  while IFS=$'\t' read -r c z a; do printf '%-34s %5s %7.4f\n' "$c" "$z" "$a"; done
IFS='|' read -ra SETS <<< "$CONFIGS"
for k in "${!SETS[@]}"; do
  cfg=${SETS[$k]}
  opts=()
  [ "$cfg" = default ] || read -ra opts <<< "$cfg"
  lab=$OUT/labels_$k.tif
  n=$("$BIN" segment "$CROP" --out "$lab" --json "${opts[@]}" | tee "$OUT/summary_$k.json" | jq .n_grains)
  score_row "$lab" | jq -r --arg c "$cfg" --arg n "$n" \
    '[$c, .slice, .foreground_accuracy, .ari, .mean_iou, .sa50, .n_pred, .n_gt, $n] | @tsv' |
    while IFS=$'\t' read -r c z a ari iou sa np ng n; do
      printf '%-34s %5s %7.4f %7.4f %7.4f %7.4f %6s %6s %6s\n' "$c" "$z" "$a" "$ari" "$iou" "$sa" "$np" "$ng" "$n"
    done
done
