#!/usr/bin/env bash
# Side-by-side benchmark of grainbreak measure / fractal against scikit-image
# (marching_cubes + mesh_surface_area + regionprops) and PoreSpy (metrics.boxcount), on the
# same phantom label volume, in one invocation; prints the time ratios and checks that the
# numbers agree (areas per grain, box counts).
#
#   bench/morph/run.sh                               # 128x384x384 phantom, 300 grains
#   SHAPE=64x192x192 GRAINS=60 bench/morph/run.sh    # quick run
#   PARTS=boxcount bench/morph/run.sh                # box counting only
#
# Box counting runs on PoreSpy's own sizes (boxcount(im, bins=10): 10 log-spaced sizes from 10
# voxels to the smallest extent), on the phantom's grain mask and, when ../shared/data exists,
# on the real furan-sand micro-CT mask; then on one grain with the paper's 1, 2, 4, ... ladder.
#
# Env: SHAPE, GRAINS, SEED, OUT, PARTS (measure,boxcount), REPEAT (box-counting timings are
# the fastest of REPEAT runs on both sides, default 5), CARGO_TARGET_DIR. Wall-clock seconds on
# a shared machine are noisy: compare the ratios.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
SHAPE=${SHAPE:-128x384x384}
GRAINS=${GRAINS:-300}
SEED=${SEED:-1}
PARTS=${PARTS:-measure,boxcount}
REPEAT=${REPEAT:-5}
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
LOAD_START=$(cut -d' ' -f1-3 /proc/loadavg)
if [[ $PARTS == *measure* ]]; then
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
fi

# box_case NAME MASK.tif SIZES: PoreSpy (its own sizes when SIZES is "bins") and grainbreak's
# boundary count on the same sizes and grid, each the fastest of REPEAT runs; grainbreak's
# in-process time (compute_seconds, file reading excluded as in the peer's timer) is the
# fastest of REPEAT single-thread runs.
box_case() {
  local name=$1 mask=$2 sizes=$3
  if [ "$sizes" = bins ]; then
    $PY bench/morph/peer.py boxcount "$mask" --bins 10 --repeat "$REPEAT" > "$OUT/peer_$name.json"
    sizes=$($PY -c "import json; print(','.join(map(str, json.load(open('$OUT/peer_$name.json'))['sizes'])))")
  else
    $PY bench/morph/peer.py boxcount "$mask" --sizes "$sizes" --repeat "$REPEAT" > "$OUT/peer_$name.json"
  fi
  local F=(fractal "$mask" --mode boundary --anchor array --sizes "$sizes" --max-size 100000 --voxel-size 20um --json)
  for i in $(seq "$REPEAT"); do RAYON_NUM_THREADS=1 "$BIN" "${F[@]}"; echo; done > "$OUT/gb_${name}_runs.jsonl"
  T[gb_${name}_1t]=$(RAYON_NUM_THREADS=1 timed --repeat "$REPEAT" "$BIN" "${F[@]}")
  T[gb_${name}_nt]=$(timed --repeat "$REPEAT" "$BIN" "${F[@]}")
}
if [[ $PARTS == *boxcount* ]]; then
  BOX_CASES=phantom
  $PY bench/morph/peer.py pad "$L" "$OUT/mask.tif"
  box_case phantom "$OUT/mask.tif" bins
  FURAN=$ROOT/../shared/data/furan-sand-ct/crop_otsu_z0-96_y160-352_x160-352_uint8_96x192x192.raw
  if [ -f "$FURAN" ]; then
    $PY bench/morph/peer.py padraw "$FURAN" 96x192x192 "$OUT/furan.tif"
    box_case furan "$OUT/furan.tif" bins
    BOX_CASES="$BOX_CASES furan"
  else
    echo "note: $FURAN not present; the real-sand box-counting case is skipped" >&2
  fi
  # The paper's ladder (1, 2, 4, ... voxels) on one grain: small boxes are where a per-box
  # Python loop pays.
  $PY bench/morph/peer.py grain "$L" "$OUT/grain.tif"
  GS=$($PY -c "
import tifffile
s = tifffile.TiffFile('$OUT/grain.tif').series[0].shape
print(','.join(str(2**k) for k in range(12) if 2**k <= max(s) // 2))")
  box_case grain "$OUT/grain.tif" "$GS"
  BOX_CASES="$BOX_CASES grain"
fi

{
  echo "{\"threads\": $THREADS, \"voxel_m\": $VOX, \"load_start\": \"$LOAD_START\", \"load\": \"$(cut -d' ' -f1-3 /proc/loadavg)\", \"parts\": \"$PARTS\", \"box_cases\": \"${BOX_CASES:-}\", \"repeat\": $REPEAT"
  for k in "${!T[@]}"; do echo ", \"$k\": ${T[$k]}"; done
  echo "}"
} > "$OUT/times.json"
echo "phantom $SHAPE, $GRAINS grains requested, seed $SEED; machine: $(nproc) cores"
$PY bench/morph/compare.py "$OUT"
