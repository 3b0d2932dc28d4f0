#!/usr/bin/env bash
# Side-by-side benchmark: grainbreak segment vs the scikit-image pipeline (median 3^3, Otsu,
# fill holes, EDT, peak_local_max, watershed) on the same dense-packing phantom, both scored
# against the phantom's exact ground truth with `grainbreak score`.
#
#   bench/segment/run.sh                 # 90x700x700 dense phantom (the issue's case)
#   SHAPE=48x256x256 GRAINS=60 bench/segment/run.sh   # quick run
#
# Env: SHAPE, GRAINS, SEED, MD (peak_local_max min_distance), OUT, CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
SHAPE=${SHAPE:-90x700x700}
GRAINS=${GRAINS:-300}
SEED=${SEED:-1}
MD=${MD:-10}
OUT=${OUT:-$ROOT/bench/out/segment}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}

cargo build --release -p grainbreak >&2
BIN=$CARGO_TARGET_DIR/release/grainbreak

if ! bench/.venv/bin/python -c "import skimage, scipy, tifffile" 2>/dev/null; then
  [ -x bench/.venv/bin/python ] || python3 -m venv bench/.venv
  bench/.venv/bin/pip install -q scikit-image scipy tifffile >&2
fi

PH=$OUT/phantom-$SHAPE-$GRAINS-$SEED
mkdir -p "$OUT"
if [ ! -f "$PH/grey.tif" ]; then
  "$BIN" phantom --out "$PH" --shape "$SHAPE" --packing dense --grains "$GRAINS" --seed "$SEED" --json > "$PH.json"
fi

bench/.venv/bin/python bench/segment/compare.py --bin "$BIN" --grey "$PH/grey.tif" --gt "$PH/labels.tif" \
  --out "$OUT" --min-distance "$MD"
