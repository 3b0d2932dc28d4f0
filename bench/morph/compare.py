"""Prints the side-by-side table of bench/morph/run.sh from the JSON/CSV outputs."""
import csv
import json
import sys

out = sys.argv[1]


def load(name):
    with open(f"{out}/{name}") as f:
        return json.load(f)


t = load("times.json")
print(f"load average at the end: {t['load']} (a shared machine: CPU ratios are the steadier figure)")
print("\n== measure: 300-grain label volume (box counting off) ==")
print("   'compute' = wall seconds in-process without file I/O (grainbreak --json compute_seconds,")
print("   1 thread; the peer's own timer); 'process' = the whole grainbreak process (start, TIFF")
print("   read, CSV write included) against the peer's in-process time: conservative for grainbreak")
for case, peer_case in [("raw", "raw"), ("hull", "raw"), ("smooth", "smooth")]:
    peer = load(f"peer_measure_{peer_case}.json")
    gbj = load(f"gb_measure_{case}.json")
    gb1, gbn = t[f"gb_measure_{case}_1t"], t[f"gb_measure_{case}_nt"]
    label = {"raw": "unsmoothed, same work", "hull": "unsmoothed + convex hulls (grainbreak only)",
             "smooth": "Gaussian sigma 0.75, same work"}[case]
    print(f"[{case}] {label}")
    print(f"    scikit-image: wall {peer['seconds']:.2f} s, CPU {peer['cpu_seconds']:.2f} s ({peer['n_labels']} labels)")
    print(f"    grainbreak compute (1 thread): {gbj['compute_seconds']:.2f} s (x{peer['seconds'] / gbj['compute_seconds']:.1f} vs peer wall)")
    print(f"    grainbreak process 1 thread: wall {gb1['wall']:.2f} s, CPU {gb1['cpu']:.2f} s (x{peer['cpu_seconds'] / gb1['cpu']:.1f} CPU); "
          f"{t['threads']} threads: wall {gbn['wall']:.2f} s (x{peer['seconds'] / gbn['wall']:.1f} wall)")
    rows = list(csv.DictReader(open(f"{out}/gb_{case}.csv")))
    sp = float(t["voxel_m"])
    ratios = sorted(float(r["area_m2"]) / (sp * sp) / peer["labels"][r["label"]]["area_vox2"] for r in rows)
    n = len(ratios)
    print(f"    area grainbreak / scikit-image over {n} grains: median {ratios[n // 2]:.4f}, "
          f"min {ratios[0]:.4f}, max {ratios[-1]:.4f}")
    nv = sum(1 for r in rows if int(r["n_voxels"]) == peer["labels"][r["label"]]["n_voxels"])
    print(f"    voxel counts identical for {nv}/{len(rows)} grains")

print("\n== box counting (boundary mode, PoreSpy's sizes and grid) ==")
peer = load("peer_boxcount.json")
gb = load("gb_boxcount.json")["objects"][0]
same = peer["counts"] == gb["counts"]
print(f"PoreSpy: wall {peer['seconds']:.2f} s, CPU {peer['cpu_seconds']:.2f} s")
cs = load("gb_boxcount.json")["compute_seconds"]
print(f"    grainbreak compute (1 thread): {cs:.3f} s (x{peer['seconds'] / cs:.1f} vs peer wall)")
for name, r in [("1 thread", t["gb_box_1t"]), (f"{t['threads']} threads", t["gb_box_nt"])]:
    print(f"    grainbreak {name}: wall {r['wall']:.3f} s (x{peer['seconds'] / r['wall']:.1f}), "
          f"CPU {r['cpu']:.3f} s (x{peer['cpu_seconds'] / r['cpu']:.1f})")
print(f"    sizes {peer['sizes']}\n    counts identical: {same}")
if not same:
    print(f"    porespy   {peer['counts']}\n    grainbreak {gb['counts']}")

print("\n== box counting one grain, sizes 1, 2, 4, ... (the paper's ladder), boundary mode ==")
peer = load("peer_boxcount_grain.json")
gb = load("gb_boxcount_grain.json")["objects"][0]
r = t["gb_grain_1t"]
cs = load("gb_boxcount_grain.json")["compute_seconds"]
print(f"    grainbreak compute: {cs:.4f} s (x{peer['seconds'] / cs:.0f} vs peer wall)")
print(f"PoreSpy: wall {peer['seconds']:.2f} s, CPU {peer['cpu_seconds']:.2f} s | grainbreak 1 thread: "
      f"wall {r['wall']:.3f} s (x{peer['seconds'] / r['wall']:.0f}), CPU {r['cpu']:.3f} s "
      f"(x{peer['cpu_seconds'] / r['cpu']:.0f})")
print(f"    sizes {peer['sizes']}\n    counts identical: {peer['counts'] == gb['counts']}")
