#!/usr/bin/env bash
# A/B of two grainbreak binaries on the same crush, alternating runs so that drift of the
# machine's speed falls on both: prints steps/s and the bond stage's seconds of each run, the
# means, and whether the two binaries' tables are byte-identical.
# Usage: bench/dem/ab.sh BIN_A BIN_B [PAIRS] [MESH]   (one thread; 500 blocks; seed 1)
set -euo pipefail
a=${1:?binary A}; b=${2:?binary B}; pairs=${3:-5}
mesh=${4:-../shared/data/sand-grain-mesh/sand_finer.stl}
[ -f "$mesh" ] || { echo "mesh $mesh not found" >&2; exit 2; }
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
run() { # binary label
  "$1" crush "$mesh" --scale-to-d 1.5mm --blocks 500 --seed 1 --threads 1 --out "$work/$2" \
    2>&1 | sed -n 's/.*(\([0-9.]*\) steps\/s.*/\1/p'
}
bond_s() { python3 -c "
import json,sys
def f(o):
    if isinstance(o,dict):
        if 'bonds' in o and 'narrow_phase' in o: return o['bonds']
        for v in o.values():
            r=f(v)
            if r is not None: return r
print('%.3f' % f(json.load(open(sys.argv[1]))))" "$1"; }
sa=0; sb=0
for i in $(seq 1 "$pairs"); do
  ra=$(run "$a" "a$i"); rb=$(run "$b" "b$i")
  echo "pair $i: A $ra steps/s (bonds $(bond_s "$work/a$i/summary.json") s)," \
       "B $rb steps/s (bonds $(bond_s "$work/b$i/summary.json") s)"
  sa=$(python3 -c "print($sa+$ra)"); sb=$(python3 -c "print($sb+$rb)")
done
python3 -c "print('mean A %.0f, B %.0f steps/s, B/A %.3f' % ($sa/$pairs, $sb/$pairs, $sb/$sa))"
for f in force_displacement.csv bond_breaks.csv fragments.csv blocks_after.vtu; do
  if cmp -s "$work/a1/$f" "$work/b1/$f"; then echo "$f: identical"; else echo "$f: DIFFERENT"; fi
done
