#!/usr/bin/env bash
# Segmentation test matrix of issue 20: gen2.py volumes (a generator independent of
# `grainbreak phantom`), grainbreak's default `segment` vs scikit-image's pipeline with its best
# min_distance per volume, and the slice-relabelling test of `grainbreak stitch`.
# See bench/segment/README-matrix.md.
#
#   bench/segment/matrix.sh                          # BIN=target/release/grainbreak
#   BIN=/path/to/grainbreak OUT=/tmp/m bench/segment/matrix.sh --cases base,small
#
# Env: BIN (default $ROOT/target/release/grainbreak; not built here), OUT (default
# $ROOT/bench/out/matrix), VENV (default /work/runs/venv-seg). Extra arguments go to matrix.py.
# Everything runs on one core: RAYON_NUM_THREADS / OMP / BLAS thread counts are set to 1.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
BIN=${BIN:-$ROOT/target/release/grainbreak}
OUT=${OUT:-$ROOT/bench/out/matrix}
VENV=${VENV:-/work/runs/venv-seg}
[ -x "$BIN" ] || { echo "no grainbreak binary at $BIN (cargo build --release -p grainbreak, or set BIN)" >&2; exit 1; }
if ! "$VENV/bin/python" -c "import skimage, scipy, tifffile, numpy" 2>/dev/null; then
  [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q scikit-image scipy tifffile numpy >&2
fi
export RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p "$OUT"
echo "load: $(uptime)" >&2
"$VENV/bin/python" bench/segment/matrix.py --bin "$BIN" --out "$OUT" "$@"
