"""Prints the side-by-side table of bench/morph/run.sh from the JSON/CSV outputs."""
import csv
import json
import sys

out = sys.argv[1]


def load(name):
    with open(f"{out}/{name}") as f:
        return json.load(f)


t = load("times.json")
print(f"load average (1, 5, 15 min) at the start: {t.get('load_start', '?')}, at the end: {t['load']} "
      "(a shared machine: CPU ratios are the steadier figure)")
if "measure" in t.get("parts", "measure"):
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

titles = {
    "phantom": "phantom grain mask (all grains as one binary object), PoreSpy's sizes (bins=10)",
    "furan": "real micro-CT: furan casting-sand Otsu mask 96x192x192 (../shared/data), PoreSpy's sizes (bins=10)",
    "grain": "one grain, the paper's ladder 1, 2, 4, ... voxels",
}
for name in t.get("box_cases", "").split():
    peer = load(f"peer_{name}.json")
    runs = [json.loads(l) for l in open(f"{out}/gb_{name}_runs.jsonl") if l.strip()]
    gb = runs[0]["objects"][0]
    cs = min(r["compute_seconds"] for r in runs)
    print(f"\n== box counting, boundary mode: {titles.get(name, name)} ==")
    print(f"    input {peer['shape']} voxels, sizes {peer['sizes']}; fastest of {peer['repeat']} runs each side")
    print(f"    PoreSpy {peer['porespy']} boxcount: wall {peer['seconds']:.3f} s, CPU {peer['cpu_seconds']:.3f} s (in-process, file read excluded)")
    print(f"    grainbreak in-process, 1 thread (compute_seconds, file read excluded): {cs:.4f} s "
          f"-> x{peer['seconds'] / cs:.1f} vs PoreSpy wall")
    for label, r in [("1 thread", t[f"gb_{name}_1t"]), (f"{t['threads']} threads", t[f"gb_{name}_nt"])]:
        print(f"    grainbreak whole process, {label} (start + TIFF read + count): wall {r['wall']:.3f} s "
              f"(x{peer['seconds'] / r['wall']:.1f}), CPU {r['cpu']:.3f} s (x{peer['cpu_seconds'] / r['cpu']:.1f})")
    same = peer["counts"] == gb["counts"] and all(r["objects"][0]["counts"] == gb["counts"] for r in runs)
    print(f"    counts identical to PoreSpy's: {same}")
    if not same:
        print(f"    porespy    {peer['counts']}\n    grainbreak {gb['counts']}")
