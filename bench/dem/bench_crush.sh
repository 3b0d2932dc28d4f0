#!/usr/bin/env bash
# Time a 500-block crush of a real grain with 1 and 2 threads (see README.md).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
mesh="${MESH:-$root/../shared/data/sand-grain-mesh/sand_finer.stl}"
out="${OUT:-$root/bench/out/dem}"
[ -f "$mesh" ] || { echo "mesh $mesh not found" >&2; exit 1; }
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
cargo build --release -p grainbreak >&2
bin="$CARGO_TARGET_DIR/release/grainbreak"
mkdir -p "$out"
for t in 1 2; do
  "$bin" crush "$mesh" --out "$out/threads$t" --scale-to-d 1.5mm --blocks 500 --seed 1 --threads "$t" --json > "$out/threads$t.json"
done
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
r = {t: json.load(open(f"{out}/threads{t}.json")) for t in (1, 2)}
for t, s in r.items():
    print(f"threads {t}: {s['steps']} steps in {s['wall_s']:.1f} s = {s['steps_per_s']:.0f} steps/s, "
          f"{s['interaction_updates_per_s']:.3g} interaction updates/s; peak {s['peak_force_n']:.2f} N, "
          f"sigma_f {s['sigma_f_pa']/1e6:.2f} MPa, fragments {s['n_fragments']} ({s['n_primary_fragments']} primary)")
print(f"2-thread speed-up: {r[1]['wall_s'] / r[2]['wall_s']:.2f}x; identical peak: {r[1]['peak_force_n'] == r[2]['peak_force_n']}")
PY
