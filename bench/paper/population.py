#!/usr/bin/env python3
"""Build the calibrated population's grain folder (issue 14 item 5) from real shapes.

  python3 bench/paper/population.py --bin target/release/grainbreak --out DIR [--n-ct 35]

Sources (../shared/data; nothing is copied into the repository):
  * the grains of the real CT crop of furan casting sand (furan-sand-ct, 96x192x192 voxels),
    segmented by `grainbreak segment --threshold otsu --markers h-maxima --no-merge
    --merge-over 0.7` (the classical pipeline as it was by default when the calibrated
    population of docs/paper-reproduction.md was made: Otsu, h-maxima, spam's merge; the
    surface threshold and the saddle-merge markers that are the defaults since 2026-12-25 give
    other grains and would need their own calibration) and meshed by
    `grainbreak measure --meshes`: whole grains only (not touching the crop's border) of at
    least 0.40 mm at the declared 20 um voxel (>= 20 voxels across), N picked evenly by size
    rank. The crop's voxel size is not stated (README), so 20 um is a placeholder scale: only
    the grains' relative sizes are used.
  * the real sand-grain mesh (sand-grain-mesh/sand_finer.stl, arbitrary units).
Each source is scaled so that its median volume-equivalent diameter is 1.5 mm, keeping the
relative sizes inside the source; the study then maps the whole folder onto 1.2-1.8 mm
(`input.mesh_scale_to_range`). Files are written as binary STL in millimetres, named by source
(`ct_<label>.stl`, `sand_finer.stl`); DIR/population.json lists where each grain came from.
No phantom grain is needed: the crop has more whole grains than the population uses.
"""
import argparse, csv, json, math, os, struct, subprocess, sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")


def read_stl(path):
    """Triangles of a binary or ASCII STL as a list of 9-float tuples."""
    b = open(path, "rb").read()
    if len(b) >= 84:
        n = struct.unpack("<I", b[80:84])[0]
        if 84 + 50 * n == len(b):
            return [struct.unpack("<9f", b[84 + 50 * i + 12:84 + 50 * i + 48]) for i in range(n)]
    tris, cur = [], []
    for line in b.decode("ascii", "replace").splitlines():
        w = line.split()
        if w and w[0] == "vertex":
            cur.extend(float(x) for x in w[1:4])
            if len(cur) == 9:
                tris.append(tuple(cur))
                cur = []
    return tris


def volume(tris):
    v = 0.0
    for t in tris:
        ax, ay, az, bx, by, bz, cx, cy, cz = t
        v += ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    return abs(v) / 6.0


def d_eq(tris):
    return (6.0 * volume(tris) / math.pi) ** (1.0 / 3.0)


def write_stl(path, tris, k):
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(b"grainbreak population grain, mm".ljust(80, b" "))
        f.write(struct.pack("<I", len(tris)))
        for t in tris:
            f.write(struct.pack("<3f", 0.0, 0.0, 0.0))
            f.write(struct.pack("<9f", *(x * k for x in t)))
            f.write(b"\0\0")
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "grainbreak"))
    ap.add_argument("--out", required=True)
    ap.add_argument("--n-ct", type=int, default=35)
    a = ap.parse_args()
    crop = os.path.join(SHARED, "furan-sand-ct", "crop_gray_z0-96_y160-352_x160-352.tif")
    sand = os.path.join(SHARED, "sand-grain-mesh", "sand_finer.stl")
    for p in (crop, sand):
        if not os.path.exists(p):
            sys.exit(f"missing {p} (needs ../shared/data)")
    work = os.path.join(a.out, "work")
    os.makedirs(work, exist_ok=True)
    labels = os.path.join(work, "furan_labels.tif")
    # The defaults of then, not the newer ones: keeps the documented, calibrated population.
    subprocess.run([a.bin, "segment", crop, "--voxel-size", "20um", "--threshold", "otsu",
                    "--markers", "h-maxima", "--no-merge", "--merge-over", "0.7",
                    "--out", labels],
                   check=True, capture_output=True)
    meshes = os.path.join(work, "furan_meshes")
    table = os.path.join(work, "furan_grains.csv")
    subprocess.run([a.bin, "measure", labels, "--out", table, "--meshes", meshes],
                   check=True, capture_output=True)
    rows = [r for r in csv.DictReader(open(table))
            if r["touches_border"] == "false" and float(r["d_eq_m"]) >= 0.40e-3]
    rows.sort(key=lambda r: (float(r["d_eq_m"]), int(r["label"])))
    if len(rows) < a.n_ct:
        sys.exit(f"only {len(rows)} whole CT grains of >= 0.40 mm, asked for {a.n_ct}")
    n = len(rows)
    pick = [rows[round(i * (n - 1) / (a.n_ct - 1))] for i in range(a.n_ct)] if a.n_ct > 1 else rows[:1]
    grains = os.path.join(a.out, "grains")
    os.makedirs(grains, exist_ok=True)
    ct = [(r["label"], read_stl(os.path.join(meshes, f"grain_{r['label']}.stl"))) for r in pick]
    ds = sorted(d_eq(t) for _, t in ct)
    k_ct = 1.5e-3 / ds[len(ds) // 2] * 1e3  # metres -> mm, median to 1.5 mm
    listing = []
    for label, t in ct:
        name = f"ct_{int(label):04d}.stl"
        write_stl(os.path.join(grains, name), t, k_ct)
        listing.append({"file": name, "source": "furan-sand-ct (grainbreak segment --threshold otsu)",
                        "label": int(label), "d_eq_mm_as_scaled": d_eq(t) * k_ct})
    t = read_stl(sand)
    k = 1.5 / d_eq(t)
    write_stl(os.path.join(grains, "sand_finer.stl"), t, k)
    listing.append({"file": "sand_finer.stl", "source": "sand-grain-mesh/sand_finer.stl",
                    "d_eq_mm_as_scaled": 1.5})
    with open(os.path.join(a.out, "population.json"), "w") as f:
        json.dump({"n_ct": len(ct), "n_sand_mesh": 1, "n_phantom": 0,
                   "ct_whole_grains_available": n, "grains": listing}, f, indent=1)
    print(f"{len(listing)} grains in {grains}: {len(ct)} CT grains (of {n} whole ones >= 0.40 mm), "
          f"1 sand-grain mesh, 0 phantom")


if __name__ == "__main__":
    main()
