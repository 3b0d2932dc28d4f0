#!/usr/bin/env bash
# Build the Python package into a fresh virtual environment exactly as a user does
# (`pip install crates/python`; maturin comes from PyPI in pip's build environment and builds
# in this workspace's target directory, so the crates compiled by `cargo test` are reused),
# then run its pytest suite. Needs python3 with venv and access to PyPI.
#
#   crates/python/test.sh            # a new venv under $TMPDIR, removed afterwards
#   VENV=/path/venv crates/python/test.sh   # keep and reuse a venv
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
if [ -z "${VENV:-}" ]; then
  TMP=$(mktemp -d)
  trap 'rm -rf "$TMP"' EXIT
  VENV=$TMP/venv
fi
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/pip" install -q --upgrade pip
"$VENV/bin/pip" install -q numpy pytest tifffile matplotlib pandas
# The pytest suite compares with the CLI binary of this checkout.
cargo build --release -p grainbreak
CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target} "$VENV/bin/pip" install -q "$ROOT/crates/python"
cd "$ROOT/crates/python"
GRAINBREAK_BIN=${GRAINBREAK_BIN:-$ROOT/target/release/grainbreak} "$VENV/bin/python" -m pytest -q tests
