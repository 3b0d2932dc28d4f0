#!/usr/bin/env python3
"""Numerics that must not move the answer (issue 14 item 2), measured with the CLI.

  python3 bench/dem/fidelity.py [--out DIR] [--only dt|rate] [--grainbreak PATH]

dt: each grain x section mode crushed at each timestep_safety of --safeties (default 0.8,0.4;
    the 2026-12-25 ladder: 0.8,0.4,0.2,0.1); prints the peak change between neighbouring
    factors and the platen-force mismatch before the peak (summary.json quasi_static).
rate: Fig. 5 of the paper: platen speeds 0.01-0.5 m/s under both readings (each platen moves
    at v; or the gap closes at v, each platen at v/2), face mode; prints F(v) / F(0.01) - 1.
Grains: ../shared/data (sand_finer.stl, rock blocks SP2A and SP3A scaled to d_eq = 1.5 mm) and
one phantom grain (grainbreak phantom, label 2). Table 1 parameters, 500 cells, seed 1.
Needs a release build (cargo build --release -p grainbreak). Writes DIR/fidelity_*.csv.
"""
import argparse, csv, json, os, subprocess, sys, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")


def crush(gb, grain, out, extra_toml="", section="face"):
    cfg = os.path.join(out, "crush.toml")
    with open(cfg, "w") as f:
        f.write(extra_toml)
    cmd = [gb, "crush", grain["path"], "--blocks", "500", "--seed", "1", "--section", section,
           "--config", cfg, "--out", os.path.join(out, "run"), "--json", "--threads", "1"] + grain["args"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        return None, r.stderr.strip().splitlines()[-1] if r.stderr else "failed"
    return json.loads(r.stdout), None


def grains(gb, work):
    g = []
    for name in ["sand-grain-mesh/sand_finer.stl", "rock-blocks/STL/SP2A.stl", "rock-blocks/STL/SP3A.stl"]:
        p = os.path.join(SHARED, name)
        if os.path.exists(p):
            g.append({"name": os.path.basename(p), "path": p, "args": ["--scale-to-d", "1.5mm"]})
    ph = os.path.join(work, "phantom")
    subprocess.run([gb, "phantom", "--out", ph, "--shape", "160x256x256", "--grains", "4",
                    "--packing", "sparse", "--seed", "7"], check=True, capture_output=True)
    g.append({"name": "phantom s7 label 2", "path": os.path.join(ph, "labels.tif"), "args": ["--label", "2"]})
    return g


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="bench/dem/out")
    ap.add_argument("--only", choices=["dt", "rate"])
    ap.add_argument("--grainbreak", default=os.path.join(ROOT, "target", "release", "grainbreak"))
    ap.add_argument("--section", default="face", help="section mode of the rate study")
    ap.add_argument("--safeties", default="0.8,0.4",
                    help="timestep_safety ladder of the dt study, e.g. 0.8,0.4,0.2,0.1")
    ap.add_argument("--sections", default="face,pfc,pfc-area", help="section modes of the dt study")
    ap.add_argument("--extra", default="", help="TOML lines added to every rate-study crush")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    work = tempfile.mkdtemp(prefix="fidelity")
    gs = grains(a.grainbreak, work)
    if a.only in (None, "dt"):
        # A ladder of safety factors, each half the one before: the change between neighbours
        # says whether the peak converges as the step shrinks (it does when the changes shrink)
        # or is set by a failure cascade that any perturbation moves (changes of either sign
        # that do not shrink).
        ladder = [float(x) for x in a.safeties.split(",")]
        rows = []
        print("grain | section | " + " | ".join(f"F({s}) N" for s in ladder) + " | "
              + " | ".join(f"{ladder[i]}->{ladder[i + 1]} %" for i in range(len(ladder) - 1))
              + " | mismatch % (each)")
        for g in gs:
            for sec in a.sections.split(","):
                r = []
                for s in ladder:
                    j, err = crush(a.grainbreak, g, work, f"timestep_safety = {s}\n", sec)
                    r.append(j)
                if None in r:
                    print(f"{g['name']} | {sec} | failed")
                    continue
                f = [j["peak_force_n"] for j in r]
                m = [j["quasi_static"]["max_force_mismatch"] for j in r]
                ch = [100 * (f[i + 1] / f[i] - 1) for i in range(len(f) - 1)]
                print(f"{g['name']} | {sec} | " + " | ".join(f"{x:.3f}" for x in f) + " | "
                      + " | ".join(f"{x:+.2f}" for x in ch) + " | "
                      + " / ".join(f"{100 * x:.2f}" for x in m), flush=True)
                rows.append([g["name"], sec] + f + ch + m + [r[0]["n_primary_fragments"]])
        with open(os.path.join(a.out, "fidelity_dt.csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["grain", "section"] + [f"peak_n_safety_{s}" for s in ladder]
                       + [f"change_pct_{ladder[i]}_to_{ladder[i + 1]}" for i in range(len(ladder) - 1)]
                       + [f"mismatch_{s}" for s in ladder] + ["primary_fragments"])
            w.writerows(rows)
    if a.only in (None, "rate"):
        rows = []
        vs = [0.01, 0.02, 0.04, 0.1, 0.2, 0.4, 0.5]
        print("grain | reading | " + " | ".join(f"{v}" for v in vs) + "  (peak N; then % vs 0.01)")
        for g in gs[:3]:
            for reading, factor in [("per-platen", 1.0), ("relative", 0.5)]:
                f = []
                for v in vs:
                    j, err = crush(a.grainbreak, g, work,
                                   f"platen_velocity_m_s = {v * factor}\n{a.extra}\n", a.section)
                    f.append(j["peak_force_n"] if j else float("nan"))
                rel = [100 * (x / f[0] - 1) for x in f]
                print(f"{g['name']} | {reading} | " + " | ".join(f"{x:.3f}" for x in f), flush=True)
                print(f"{g['name']} | {reading} | " + " | ".join(f"{x:+.2f}%" for x in rel), flush=True)
                rows.append([g["name"], reading] + f)
        with open(os.path.join(a.out, f"fidelity_rate_{a.section}.csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["grain", "reading"] + [f"peak_n_at_{v}_m_s" for v in vs])
            w.writerows(rows)


if __name__ == "__main__":
    sys.exit(main())
