#!/usr/bin/env bash
# Side-by-side crush benchmark: YADE (bonded spheres, JCFpm) vs grainbreak (bonded blocks) on the
# same grain, one thread each, then grainbreak with two threads (see README.md).
#
#   bench/dem/bench_crush.sh              # installs YADE if missing, builds, runs, prints ratios
#   SKIP_YADE=1 bench/dem/bench_crush.sh  # grainbreak only
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
mesh="${MESH:-$root/../shared/data/sand-grain-mesh/sand_finer.stl}"
out="${OUT:-$root/bench/out/dem}"
d_mm="${D_MM:-1.5}"
blocks="${BLOCKS:-500}"
seed="${SEED:-1}"
[ -f "$mesh" ] || { echo "mesh $mesh not found" >&2; exit 1; }
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
if [ -z "${SKIP_YADE:-}" ] && ! command -v yade >/dev/null; then
  echo "installing YADE from Debian (apt-get install -y yade) ..." >&2
  sudo=""
  [ "$(id -u)" = 0 ] || sudo=sudo
  # On a fresh machine the package lists may be empty or stale: update once and retry.
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y yade >&2 \
    || { $sudo apt-get update >&2 && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y yade >&2; }
  command -v yade >/dev/null || { echo "YADE did not install; rerun with SKIP_YADE=1 for grainbreak only" >&2; exit 1; }
fi
cargo build --release -p grainbreak >&2
cargo build --release -p grainbreak-dem --example export_spheres >&2
bin="$CARGO_TARGET_DIR/release/grainbreak"
mkdir -p "$out"
echo "machine load before the runs: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores" >&2
if [ -z "${SKIP_YADE:-}" ]; then
  # The same grain for YADE: one ball per Voronoi cell of grainbreak's block model (centroid and
  # volume of the cell), same pose, scale and seed.
  "$CARGO_TARGET_DIR/release/examples/export_spheres" "$mesh" "$blocks" "$d_mm" "$seed" > "$out/spheres.csv"
  echo "YADE, 1 thread ..." >&2
  (cd "$out" && SPHERES="$out/spheres.csv" OUT_JSON="$out/yade.json" yade -j1 -n -x "$here/yade_crush.py" > "$out/yade.log" 2>&1)
fi
for t in 1 2; do
  echo "grainbreak, $t thread(s) ..." >&2
  "$bin" crush "$mesh" --out "$out/threads$t" --scale-to-d "${d_mm}mm" --blocks "$blocks" --seed "$seed" \
    --threads "$t" --json > "$out/threads$t.json"
done
echo "machine load after the runs: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
g = {t: json.load(open(f"{out}/threads{t}.json")) for t in (1, 2)}
y = json.load(open(f"{out}/yade.json")) if os.path.exists(f"{out}/yade.json") else None

print(f"{'':28}{'steps':>9}{'wall s':>9}{'steps/s':>9}{'updates/s':>11}{'dt s':>10}{'peak N':>8}{'sigma_f MPa':>12}  stop")
rows = []
if y:
    rows.append((f"YADE JCFpm, {y['n_spheres']} balls, 1 thr", y))
rows += [(f"grainbreak, {g[t]['n_blocks']} blocks, {t} thr", g[t]) for t in (1, 2)]
for name, s in rows:
    print(f"{name:28}{s['steps']:>9}{s['wall_s']:>9.1f}{s['steps_per_s']:>9.0f}{s['interaction_updates_per_s']:>11.3g}"
          f"{s['dt_s']:>10.2e}{s['peak_force_n']:>8.2f}{s['sigma_f_pa']/1e6:>12.2f}  {s['stop_reason']}")
if y:
    print(f"YADE: {y['n_bonds']} bonds at the start, {y['n_broken']} broken; grainbreak: {g[1]['n_bonds'] - g[1]['model']['n_rigid_links']} bonds "
          f"(+{g[1]['model']['n_rigid_links']} rigid links), {g[1]['n_broken']} broken, {g[1]['model']['n_bodies']} rigid bodies")
    print(f"wall-time ratio YADE / grainbreak (1 thread each, whole crush): {y['wall_s'] / g[1]['wall_s']:.2f}x")
    print(f"steps/s ratio grainbreak / YADE: {g[1]['steps_per_s'] / y['steps_per_s']:.2f}x; "
          f"interaction updates/s ratio: {g[1]['interaction_updates_per_s'] / y['interaction_updates_per_s']:.2f}x")
print(f"grainbreak 2-thread speed-up: {g[1]['wall_s'] / g[2]['wall_s']:.2f}x; identical peak with 1 and 2 threads: "
      f"{g[1]['peak_force_n'] == g[2]['peak_force_n']}")
for t in (1,):
    s = g[t]
    print(f"grainbreak fragments: {s['n_fragments']} ({s['n_primary_fragments']} primary) strict, "
          f"{s['fragments_loose']['n_fragments']} ({s['fragments_loose']['n_primary_fragments']} primary) ignoring unloaded bonds; "
          f"force mismatch before peak {100 * s['quasi_static']['max_force_mismatch']:.2f} %")
PY
