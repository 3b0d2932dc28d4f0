#!/usr/bin/env bash
# Side-by-side benchmark of grainbreak measure / fractal against scikit-image
# (marching_cubes + mesh_surface_area + regionprops) and PoreSpy (metrics.boxcount), on the
# same phantom label volume, in one invocation; prints the time ratios and checks that the
# numbers agree (areas per grain, box counts).
#
#   bench/morph/run.sh                               # 128x384x384 phantom, 300 grains
#   SHAPE=64x192x192 GRAINS=60 bench/morph/run.sh    # quick run
#
# Env: SHAPE, GRAINS, SEED, OUT, CARGO_TARGET_DIR. Wall-clock seconds on a shared machine are
# noisy: compare the ratios.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
SHAPE=${SHAPE:-128x384x384}
GRAINS=${GRAINS:-300}
SEED=${SEED:-1}
OUT=${OUT:-$ROOT/bench/out/morph}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
mkdir -p "$OUT"

cargo build --release -p grainbreak >&2
BIN=$CARGO_TARGET_DIR/release/grainbreak
if ! bench/.venv/bin/python -c "import skimage, scipy, tifffile, porespy" 2>/dev/null; then
  [ -x bench/.venv/bin/python ] || python3 -m venv bench/.venv
  bench/.venv/bin/pip install -q scikit-image scipy porespy tifffile >&2
fi
PY=bench/.venv/bin/python
THREADS=$(nproc)

PH=$OUT/phantom-$SHAPE-$GRAINS-$SEED
if [ ! -f "$PH/labels.tif" ]; then
  "$BIN" phantom --out "$PH" --shape "$SHAPE" --packing dense --grains "$GRAINS" --seed "$SEED" --json > "$PH.json"
fi
L=$PH/labels.tif
VOX=$("$BIN" info "$L" --json | $PY -c "import json,sys; print(json.load(sys.stdin)['spacing_m'][0])")

# Wall and CPU seconds of one command as JSON, process start and file reading included (the
# peer's timing starts after its file is read, so the ratios are conservative for grainbreak).
timed() { $PY bench/morph/peer.py time "$@"; }

declare -A T
# raw: unsmoothed, the same work as the peer; hull: plus convexity (grainbreak only);
# smooth: Gaussian sigma 0.75 before marching cubes on both sides (spam's recipe).
for case in raw hull smooth; do
  s=0; extra=--no-convexity
  [ $case = smooth ] && s=0.75
  [ $case = hull ] && extra=
  [ $case != hull ] && $PY bench/morph/peer.py measure "$L" --smooth $s > "$OUT/peer_measure_$case.json"
  M=(measure "$L" --out "$OUT/gb_$case.csv" --smooth $s --no-fd $extra --json)
  RAYON_NUM_THREADS=1 "$BIN" "${M[@]}" > "$OUT/gb_measure_$case.json"
  T[gb_measure_${case}_1t]=$(RAYON_NUM_THREADS=1 timed "$BIN" "${M[@]}")
  T[gb_measure_${case}_nt]=$(timed "$BIN" "${M[@]}")
done

$PY bench/morph/peer.py pad "$L" "$OUT/mask.tif"
SIZES=$($PY -c "
import numpy as np, tifffile
s = tifffile.TiffFile('$OUT/mask.tif').series[0].shape
print(','.join(str(x) for x in np.unique(np.logspace(1, np.log10(min(s)), 10).astype(int))))")
$PY bench/morph/peer.py boxcount "$OUT/mask.tif" --sizes "$SIZES" > "$OUT/peer_boxcount.json"
FR=(fractal "$OUT/mask.tif" --mode boundary --anchor array --sizes "$SIZES" --max-size 100000 --voxel-size 20um --json)
RAYON_NUM_THREADS=1 "$BIN" "${FR[@]}" > "$OUT/gb_boxcount.json"
T[gb_box_1t]=$(RAYON_NUM_THREADS=1 timed "$BIN" "${FR[@]}")
T[gb_box_nt]=$(timed "$BIN" "${FR[@]}")

# The paper's ladder (1, 2, 4, ... voxels) on one grain: small boxes are where a per-box
# Python loop pays.
$PY bench/morph/peer.py grain "$L" "$OUT/grain.tif"
GS=$($PY -c "
import tifffile
s = tifffile.TiffFile('$OUT/grain.tif').series[0].shape
print(','.join(str(2**k) for k in range(12) if 2**k <= max(s) // 2))")
$PY bench/morph/peer.py boxcount "$OUT/grain.tif" --sizes "$GS" > "$OUT/peer_boxcount_grain.json"
FG=(fractal "$OUT/grain.tif" --mode boundary --anchor array --sizes "$GS" --max-size 100000 --voxel-size 20um --json)
RAYON_NUM_THREADS=1 "$BIN" "${FG[@]}" > "$OUT/gb_boxcount_grain.json"
T[gb_grain_1t]=$(RAYON_NUM_THREADS=1 timed "$BIN" "${FG[@]}")

{
  echo "{\"threads\": $THREADS, \"voxel_m\": $VOX, \"load\": \"$(cut -d' ' -f1-3 /proc/loadavg)\""
  for k in "${!T[@]}"; do echo ", \"$k\": ${T[$k]}"; done
  echo "}"
} > "$OUT/times.json"
echo "phantom $SHAPE, $GRAINS grains requested, seed $SEED; machine: $(nproc) cores"
$PY bench/morph/compare.py "$OUT"
