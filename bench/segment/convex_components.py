"""Prototype for issue 20 (not in grainbreak's pipeline): peak_local_max markers at one
min_distance, then every connected solid component whose solidity (voxels / convex-hull volume of
its voxel centres) reaches a threshold is kept as one grain, whatever its markers said. Dense
clusters keep the watershed's split; isolated convex grains are no longer over-split.

    python bench/segment/convex_components.py --bin target/release/grainbreak --matrix OUT \
        --cases sparse,base --min-distance 3 --solidity 0.85

OUT is a bench/segment/matrix.sh output folder (grey.tif, labels.tif and results.json per case);
prints grainbreak score's ARI / SA50 / IoU>0.9 fraction / count for the plain markers, the
prototype, and the matrix's scikit-image best and grainbreak default.
"""
import argparse
import json
import os
import subprocess

import numpy as np
import tifffile
from scipy import ndimage as ndi
from scipy.spatial import ConvexHull


def score(binary, pred, gt):
    r = subprocess.run([binary, "score", pred, gt, "--json"], capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    return [round(j[k], 4) for k in ("ari", "sa50", "frac_iou_gt_09")] + [j["n_pred"]], j["n_gt"]


def solidity(coords):
    if len(coords) < 20:
        return 1.0
    # A tiny deterministic jitter keeps Qhull off degenerate (coplanar) voxel sets.
    jit = np.random.default_rng(0).uniform(-1e-3, 1e-3, coords.shape)
    try:
        return len(coords) / max(ConvexHull(coords + jit).volume, 1.0)
    except Exception:  # noqa: BLE001 (flat components: treat as convex)
        return 1.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--matrix", required=True)
    ap.add_argument("--cases", required=True)
    ap.add_argument("--min-distance", type=int, default=3)
    ap.add_argument("--solidity", type=float, default=0.85)
    a = ap.parse_args()
    res = json.load(open(os.path.join(a.matrix, "results.json")))
    by = {c["case"]: c for c in res["cases"]}
    for case in a.cases.split(","):
        d = os.path.join(a.matrix, case)
        gt = os.path.join(d, "labels.tif")
        pk = os.path.join(d, f"pk{a.min_distance}.tif")
        subprocess.run([a.bin, "segment", os.path.join(d, "grey.tif"), "--out", pk, "--markers", "peak-local-max",
                        "--min-distance", str(a.min_distance), "--no-merge"], capture_output=True, check=True)
        lab = tifffile.imread(pk)
        cc, n = ndi.label(lab > 0, structure=np.ones((3, 3, 3)))
        out, nxt, whole = lab.copy(), int(lab.max()) + 1, 0
        for i, sl in enumerate(ndi.find_objects(cc), start=1):
            m = cc[sl] == i
            if len(np.unique(lab[sl][m])) < 2:
                continue
            if solidity(np.argwhere(m).astype(float)) >= a.solidity:
                out[sl][m] = nxt
                nxt += 1
                whole += 1
        hp = os.path.join(d, "convex_components.tif")
        tifffile.imwrite(hp, out.astype(np.uint32), compression="zlib")
        (s_pk, n_gt), (s_hp, _) = score(a.bin, pk, gt), score(a.bin, hp, gt)
        row = [f"{case}: truth {n_gt}", f"pk{a.min_distance} {s_pk}",
               f"+ convex components ({whole} of {n} components kept whole) {s_hp}"]
        if case in by:
            k, g = by[case]["skimage"]["score"], by[case]["grainbreak"]["score"]
            pick = lambda s: [round(s[x], 4) for x in ("ari", "sa50", "frac_iou_gt_09")] + [s["n_pred"]]  # noqa: E731
            row += [f"sk best md {by[case]['skimage']['best_md']} {pick(k)}", f"default {pick(g)}"]
        print(" | ".join(row), flush=True)


if __name__ == "__main__":
    main()
