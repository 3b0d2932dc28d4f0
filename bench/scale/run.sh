#!/usr/bin/env bash
# Volumes larger than memory (issue 19): a sphere phantom of at least 512 x 2048 x 2048 u16
# voxels (4 GiB of grey values, 8 GiB of truth labels) written slab by slab as Zarr, then
# segmented and measured under --memory-limit 2GB, with wall time and peak RSS of each step,
# and the segmentation scored against the truth slab by slab. Then the same chunked path on
# a volume that fits, against the in-memory path.
#
#   bench/scale/run.sh [WORKDIR]     (default /tmp/gb-scale; the grey phantom alone is 3.8 GB on disk)
#   GB_SCALE_SHAPE=128x512x512 bench/scale/run.sh   (a quick run of the same steps)
#
# Environment: GB (the grainbreak binary; default target/release/grainbreak), GB_SCALE_SHAPE,
# GB_SCALE_SIZES (sphere diameters), GB_SCALE_LIMIT (memory limit).
set -euo pipefail
cd "$(dirname "$0")/../.."
W=${1:-/tmp/gb-scale}
GB=${GB:-target/release/grainbreak}
SHAPE=${GB_SCALE_SHAPE:-512x2048x2048}
SIZES=${GB_SCALE_SIZES:-0.40mm:0.48mm}
LIMIT=${GB_SCALE_LIMIT:-2GB}
[ -x "$GB" ] || { echo "build first: cargo build --release (or set GB)" >&2; exit 1; }
mkdir -p "$W"
timed() { # name, command...: prints wall s and peak RSS MiB, keeps them in $W/times.txt
  local name=$1; shift
  /usr/bin/time -f "%e %M" -o "$W/.t" "$@"
  read -r wall kb < "$W/.t"
  printf '%-28s wall %8.1f s   peak RSS %8.1f MiB\n' "$name" "$wall" "$(echo "$kb/1024" | bc -l)" | tee -a "$W/times.txt" >&2
}
: > "$W/times.txt"
echo "== $SHAPE u16 sphere phantom, d $SIZES, memory limit $LIMIT ($(nproc) threads, load $(cut -d' ' -f1-3 /proc/loadavg))"
timed "phantom (streamed)" "$GB" phantom --spheres --shape "$SHAPE" --sizes "$SIZES" --noise 0.06 --seed 1 --out "$W/ph" --json > "$W/phantom.json"
cat "$W/phantom.json"; echo
du -sh "$W/ph/grey.zarr" "$W/ph/labels.zarr"
timed "segment (chunked)" "$GB" --memory-limit "$LIMIT" segment "$W/ph/grey.zarr" --out "$W/labels.zarr" --summary "$W/segment.json" --json > /dev/null
python3 - "$W/segment.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
print("grains", d["n_grains"], "| chunks", d["chunked"], "| threshold", d["threshold"])
print("steps (s, summed over chunks):", ", ".join(f'{t["step"]} {t["seconds"]:.0f}' for t in d["timings_s"]))
PY
timed "measure (streamed)" "$GB" --memory-limit "$LIMIT" measure "$W/labels.zarr" --stream --out "$W/grains.csv" --json > "$W/measure.json"
echo "measured rows: $(($(wc -l < "$W/grains.csv") - 1))"
timed "score vs truth (streamed)" "$GB" --memory-limit "$LIMIT" score "$W/labels.zarr" "$W/ph/labels.zarr" --stream --json > "$W/score.json"
python3 - "$W/score.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f'truth {s["n_gt"]} | found {s["n_pred"]} | ARI {s["ari"]:.4f} | IoU>0.5 {s["frac_iou_gt_05"]:.4f} | split {s["n_split"]} merged {s["n_merged"]}')
PY

# The chunked path on a volume that fits, against the in-memory path.
FIT=${GB_SCALE_FIT_SHAPE:-128x512x512}
echo "== fits: $FIT, in memory vs chunked under --memory-limit 256MB"
timed "phantom fit" "$GB" phantom --spheres --shape "$FIT" --sizes "$SIZES" --noise 0.06 --seed 2 --out "$W/fit" --json > /dev/null
timed "segment fit in memory" "$GB" segment "$W/fit/grey.zarr" --out "$W/fit/mem.zarr" --json > /dev/null
timed "segment fit chunked" "$GB" --memory-limit 256MB segment "$W/fit/grey.zarr" --out "$W/fit/chunked.zarr" --chunked --summary "$W/fit/chunked.json" --json > /dev/null
"$GB" score "$W/fit/chunked.zarr" "$W/fit/mem.zarr" --json > "$W/fit/agree.json"
python3 - "$W/fit/agree.json" "$W/fit/chunked.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); c = json.load(open(sys.argv[2]))
print(f'chunked {s["n_pred"]} grains vs in memory {s["n_gt"]}: ARI {s["ari"]:.6f}, IoU>0.9 {s["frac_iou_gt_09"]:.4f}; chunks {c["chunked"]}')
PY
