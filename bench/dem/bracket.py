#!/usr/bin/env python3
"""Bracket what the paper leaves unstated (issue 14 item 4).

Crushes the same grains at N_c = 500 with Table 1's strengths unchanged under one-factor-at-a-
time changes of the parameters the paper does not state, and prints sigma_0 and m of each
configuration next to the paper's simulated sigma_0 = 51.38 MPa, m = 3.15:

  base      pfc section (PFC 7's definitions), pb_rmul 1, pb_mcf 1, bonds on shared faces,
            each platen at 0.04 m/s
  rmul0.75  bond_radius_multiplier 0.75          rmul0.5  bond_radius_multiplier 0.5
  rmul0.6   bond_radius_multiplier 0.6 (interpolated after the first bracket)
  rmul0.52  bond_radius_multiplier 0.52 (the pb_rmul^2 scaling's prediction for 51.38 MPa)
  rmul0.55  bond_radius_multiplier 0.55 (0.52 gave -6.1 % at the former 0.8 step)
  rmul0.52-dt0.2  rmul0.52 at half the default time-step factor (0.2)
  rmul0.52-v0.01  rmul0.52 with each platen at 0.01 m/s (a quarter of the paper's speed)
  mcf0      moment_factor 0 (bond moments do not load the bond)
  gap       also bond edge and vertex contacts (bond_gap_ratio 0)
  relative  0.02 m/s per platen (0.04 m/s relative speed)
  face      the face section (the shared face polygon)
  pfc-area  a disc of the shared face's area

Grains: the real sand grain mesh and the three closed rock meshes in ../shared/data, and
phantom grains (grainbreak phantom + measure --meshes) to fill up to --grains; each is scaled
to a volume-equivalent diameter spread evenly over 1.2-1.8 mm in grain order (the paper's
range). Usage:

  python3 bench/dem/bracket.py --bin target/release/grainbreak [--grains 10] [--configs base,gap]

Writes bench/out/bracket/results.csv (one row per crush) and summary.csv, and prints the table.
A crush already in results.csv is not rerun (resume).
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")

CONFIGS = {
    "base": {"bond_section": '"pfc"'},
    "rmul0.75": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.75"},
    "rmul0.5": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.5"},
    # Chosen after the first bracket: sigma_f scales close to pb_rmul^2 (the bond area), and
    # 0.5 / 0.75 bracket the paper's sigma_0; this is the interpolated multiplier.
    "rmul0.6": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.6"},
    # The pb_rmul^2 scaling's prediction for the paper's 51.38 MPa: sqrt(51.38 / 189.6).
    "rmul0.52": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.52"},
    # After the 2026-12-24 bracket (0.52: -6.1 %, growing more slowly than pb_rmul^2 near 0.5).
    "rmul0.55": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.55"},
    # The time-step check on the population (issue 14 item 2): rmul0.52 at half the default
    # time-step factor (0.2 of the leapfrog limit instead of 0.4).
    "rmul0.52-dt0.2": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.52",
                       "timestep_safety": "0.2"},
    # The loading-rate check on the population: rmul0.52 with each platen at 0.01 m/s.
    "rmul0.52-v0.01": {"bond_section": '"pfc"', "bond_radius_multiplier": "0.52",
                       "platen_velocity_m_s": "0.01"},
    "mcf0": {"bond_section": '"pfc"', "moment_factor": "0.0"},
    "gap": {"bond_section": '"pfc"', "bond_gap_ratio": "0.0"},
    "relative": {"bond_section": '"pfc"', "platen_velocity_m_s": "0.02"},
    "face": {"bond_section": '"face"'},
    "pfc-area": {"bond_section": '"pfc-area"'},
}


def real_meshes():
    out = []
    sand = os.path.join(SHARED, "sand-grain-mesh", "sand.stl")
    if os.path.exists(sand):
        out.append(("sand", sand))
    # SP1A is open (not watertight): left out.
    for r in ["SP2A", "SP2B", "SP3A"]:
        p = os.path.join(SHARED, "rock-blocks", "STL", r + ".stl")
        if os.path.exists(p):
            out.append((r, p))
    return out


def phantom_meshes(gb, work, n):
    """n phantom grain meshes: whole grains first, then the largest."""
    if n <= 0:
        return []
    ph = os.path.join(work, "phantom")
    subprocess.run([gb, "phantom", "--out", ph, "--shape", "96x192x192", "--grains", "30",
                    "--packing", "sparse", "--seed", "7"], check=True, capture_output=True)
    meshes = os.path.join(work, "meshes")
    table = os.path.join(work, "particles.csv")
    subprocess.run([gb, "measure", os.path.join(ph, "labels.tif"), "--out", table,
                    "--meshes", meshes, "--no-fd", "--no-convexity"], check=True,
                   capture_output=True)
    rows = list(csv.DictReader(open(table)))
    # Whole grains first (most phantom grains touch the box and are cut flat there), largest
    # first within each group.
    rows.sort(key=lambda r: (r["touches_border"] == "true", -float(r["n_voxels"])))
    out = []
    for r in rows[:n]:
        p = os.path.join(meshes, "grain_%s.stl" % r["label"])
        if os.path.exists(p):
            out.append(("phantom%s" % r["label"], p))
    return out


def crush(gb, mesh, d_mm, cfg_name, work, threads):
    cfg = os.path.join(work, "cfg_%s.toml" % cfg_name)
    with open(cfg, "w") as f:
        for k, v in CONFIGS[cfg_name].items():
            f.write("%s = %s\n" % (k, v))
    out = tempfile.mkdtemp(dir=work)
    t = time.time()
    r = subprocess.run([gb, "crush", mesh, "--scale-to-d", "%.4fmm" % d_mm, "--blocks", "500",
                        "--seed", "1", "--config", cfg, "--threads", str(threads), "--json",
                        "--out", out], capture_output=True, text=True)
    wall = time.time() - t
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "rc %d" % r.returncode,
                "wall_s": wall}
    s = json.loads(r.stdout)
    return {
        "peak_force_n": s["peak_force_n"],
        "sigma_f_mpa": s["sigma_f_pa"] / 1e6,
        "d_eq_mm": s["d_eq_m"] * 1e3,
        "n_primary": s["n_primary_fragments"],
        "n_bonds": s["n_bonds"],
        "stop": s["stop_reason"],
        "mismatch": s["quasi_static"]["max_force_mismatch"],
        "wall_s": wall,
    }


def weibull(gb, values, work):
    p = os.path.join(work, "w.csv")
    with open(p, "w") as f:
        f.write("sigma_f_mpa\n")
        for v in values:
            f.write("%r\n" % v)
    r = subprocess.run([gb, "weibull", p, "--column", "sigma_f_mpa", "--json"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return None
    return json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "grainbreak"))
    ap.add_argument("--grains", type=int, default=10)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "out", "bracket"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    work = tempfile.mkdtemp(prefix="bracket-")
    grains = real_meshes()
    grains += phantom_meshes(a.bin, work, a.grains - len(grains))
    grains = grains[: a.grains]
    n = len(grains)
    ds = [1.2 + 0.6 * i / max(n - 1, 1) for i in range(n)]
    print("grains: %s" % ", ".join("%s (%.3f mm)" % (g[0], d) for g, d in zip(grains, ds)))
    res_path = os.path.join(a.out, "results.csv")
    fields = ["config", "grain", "d_target_mm", "peak_force_n", "sigma_f_mpa", "d_eq_mm",
              "n_primary", "n_bonds", "stop", "mismatch", "wall_s", "error"]
    done = {}
    if os.path.exists(res_path):
        for r in csv.DictReader(open(res_path)):
            done[(r["config"], r["grain"])] = r
    configs = [c for c in a.configs.split(",") if c]
    for c in configs:
        if c not in CONFIGS:
            sys.exit("unknown configuration %s (known: %s)" % (c, ", ".join(CONFIGS)))
    for c in configs:
        for (name, mesh), d in zip(grains, ds):
            if (c, name) in done:
                continue
            r = crush(a.bin, mesh, d, c, work, a.threads)
            row = {"config": c, "grain": name, "d_target_mm": "%.4f" % d}
            row.update({k: (("%.6g" % v) if isinstance(v, float) else v) for k, v in r.items()})
            done[(c, name)] = row
            new = not os.path.exists(res_path)
            with open(res_path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                if new:
                    w.writeheader()
                w.writerow(row)
            print("%-9s %-10s %s" % (c, name, r), flush=True)
    print()
    print("%-9s %3s %10s %8s %10s %12s %10s" % ("config", "n", "sigma0 MPa", "m", "vs 51.38", "primary 2-4", "mean mism"))
    summary = []
    for c in configs:
        rows = [done[(c, g[0])] for g in grains if (c, g[0]) in done and done[(c, g[0])].get("sigma_f_mpa")]
        s = [float(r["sigma_f_mpa"]) for r in rows]
        w = weibull(a.bin, s, work) if len(s) >= 3 else None
        sig0 = w["sigma0"] if w and "sigma0" in w else None
        m = w["m"] if w and "m" in w else None
        m_ci = w.get("m_ci") if w else None
        prim = sum(1 for r in rows if 2 <= int(r["n_primary"]) <= 4)
        mism = sum(float(r["mismatch"]) for r in rows) / max(len(rows), 1)
        summary.append({"config": c, "n": len(s), "sigma_0_mpa": sig0, "m": m,
                        "m_ci": m_ci, "sigma0_ci": w.get("sigma0_ci") if w else None,
                        "rel_to_paper": (sig0 / 51.38 - 1) if sig0 else None,
                        "primary_2_4": prim, "mean_mismatch": mism})
        print("%-9s %3d %10s %8s %10s %8d/%-3d %10.3f" % (
            c, len(s), "%.2f" % sig0 if sig0 else "-", "%.2f" % m if m else "-",
            "%+.1f %%" % (100 * (sig0 / 51.38 - 1)) if sig0 else "-", prim, len(rows), mism))
    with open(os.path.join(a.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)


if __name__ == "__main__":
    main()
