#!/usr/bin/env bash
# Automatic mask generation on 1024 x 1024 slices, side by side in one invocation:
# candle-transformers' own Sam::generate_masks (the peer) and grainbreak's AMG
# (grainbreak_sam::CandlePredictor behind grainbreak_segment's generate_masks), same random
# MobileSAM weights (random weights cost the same FLOPs), same image, same n x n grid, both
# including the image encoder. Prints both times and the ratios.
#
#   bench/sam/run.sh                          # 8 x 8 grid (64 prompts), MobileSAM
#   bench/sam/run.sh --points-per-side 32     # the paper's grid (the peer takes ~10 min)
#   bench/sam/run.sh --points-per-side 16 --lowered            # + filters off (post-processing)
#   bench/sam/run.sh --points-per-side 32 --slices 2 --slice-workers 2   # + slice parallelism
#   bench/sam/run.sh --variant vit-b          # ViT-B encoder (decoder identical)
#
# The build runs first; the timed part runs under the shared lock /tmp/bench.lock (flock) so
# that no two benchmarks on the machine overlap. The load average is printed before and after.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}"
nice -n 10 cargo build --release -p grainbreak-sam --example amg_bench
bin="$CARGO_TARGET_DIR/release/examples/amg_bench"
run() {
    echo "load before the run: $(uptime)"
    "$bin" "$@"
    echo "load after the run: $(uptime)"
}
if command -v flock >/dev/null; then
    export -f run
    export bin
    flock /tmp/bench.lock bash -c 'run "$@"' _ "$@"
else
    run "$@"
fi
