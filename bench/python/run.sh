#!/usr/bin/env bash
# Python package overhead against the CLI (issue 18): builds the CLI and the package into a
# venv (bench/.venv-python), then runs overhead.py. Env: SHAPE, GRAINS, REPEATS, THREADS.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
cargo build --release -p grainbreak >&2
V=$ROOT/bench/.venv-python
[ -x "$V/bin/python" ] || python3 -m venv "$V"
"$V/bin/pip" install -q numpy
CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target} "$V/bin/pip" install -q "$ROOT/crates/python"
"$V/bin/python" bench/python/overhead.py --bin "$ROOT/target/release/grainbreak" \
  --shape "${SHAPE:-96x256x256}" --grains "${GRAINS:-120}" --repeats "${REPEATS:-5}" --threads "${THREADS:-2}"
