#!/usr/bin/env bash
# Automatic mask generation on one 1024 x 1024 slice, side by side in one invocation:
# candle-transformers' own Sam::generate_masks (the peer) and grainbreak's AMG
# (grainbreak_sam::CandlePredictor behind grainbreak_segment's generate_masks), same random
# MobileSAM weights (random weights cost the same FLOPs), same image, same n x n grid, both
# including the image encoder. Prints both times and the ratio.
#
#   bench/sam/run.sh                          # 8 x 8 grid (64 prompts), MobileSAM
#   bench/sam/run.sh --points-per-side 32     # the paper's grid (the peer takes ~10 min)
#   bench/sam/run.sh --variant vit-b          # ViT-B encoder (decoder identical)
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}"
nice -n 10 cargo build --release -p grainbreak-sam --example amg_bench
echo "load before the run: $(uptime)"
"$CARGO_TARGET_DIR/release/examples/amg_bench" "$@"
echo "load after the run: $(uptime)"
