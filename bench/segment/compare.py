"""Run the scikit-image pipeline and grainbreak on one grey volume, score both against the
ground truth with `grainbreak score`, print accuracy side by side and the speed ratio.

Timing: each pipeline is timed from reading the grey volume to having written the labels
(end to end, as a user runs it), and separately for the computation alone (grainbreak's
own step timings without read/write; scikit-image's steps without tifffile I/O).
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import scipy
import skimage
import tifffile
from scipy import ndimage as ndi
from skimage.feature import peak_local_max
from skimage.filters import threshold_otsu
from skimage.segmentation import watershed


def skimage_pipeline(grey_path, out_path, min_distance):
    t_start = time.perf_counter()
    grey = tifffile.imread(grey_path)
    steps = {}
    t = time.perf_counter()
    med = ndi.median_filter(grey, size=3)
    steps["median"] = time.perf_counter() - t
    t = time.perf_counter()
    thr = threshold_otsu(med)
    mask = med > thr
    steps["threshold"] = time.perf_counter() - t
    t = time.perf_counter()
    mask = ndi.binary_fill_holes(mask)
    steps["fill_holes"] = time.perf_counter() - t
    t = time.perf_counter()
    dist = ndi.distance_transform_edt(mask)
    steps["edt"] = time.perf_counter() - t
    t = time.perf_counter()
    coords = peak_local_max(dist, min_distance=min_distance, exclude_border=False)
    markers = np.zeros(dist.shape, dtype=np.int32)
    order = np.lexsort(coords.T[::-1])  # raster order labels
    markers[tuple(coords[order].T)] = np.arange(1, len(coords) + 1)
    steps["markers"] = time.perf_counter() - t
    t = time.perf_counter()
    labels = watershed(-dist, markers, mask=mask)
    steps["watershed"] = time.perf_counter() - t
    compute = sum(steps.values())
    # zlib level 1, as grainbreak writes its labels (deflate "fast"): the same work.
    tifffile.imwrite(out_path, labels.astype(np.uint32), compression="zlib", compressionargs={"level": 1})
    total = time.perf_counter() - t_start
    return {"threshold": float(thr), "n_markers": int(len(coords)), "steps_s": steps, "compute_s": compute, "total_s": total}


def grainbreak_run(binary, grey_path, out_path, extra):
    t = time.perf_counter()
    r = subprocess.run([binary, "segment", grey_path, "--out", out_path, "--json"] + extra,
                       check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t
    j = json.loads(r.stdout)
    compute = sum(s["seconds"] for s in j["timings_s"] if s["step"] not in ("read", "write"))
    return {"threshold": j["threshold"], "n_markers": j["n_markers"], "steps_s": {s["step"]: s["seconds"] for s in j["timings_s"]},
            "compute_s": compute, "total_s": wall, "threads": j["threads"]}


def score(binary, pred, gt):
    r = subprocess.run([binary, "score", pred, gt, "--json"], check=True, capture_output=True, text=True)
    return json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--grey", required=True)
    ap.add_argument("--gt", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--min-distance", type=int, default=10)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    shape = tifffile.imread(a.grey).shape
    print(f"volume {a.grey} shape {shape}; scikit-image {skimage.__version__}, scipy {scipy.__version__}, numpy {np.__version__}")
    print(f"load average at start {os.getloadavg()}")

    runs = {}
    sk_out = os.path.join(a.out, "skimage_labels.tif")
    runs["scikit-image (peaks md=%d)" % a.min_distance] = (skimage_pipeline(a.grey, sk_out, a.min_distance), sk_out)
    configs = {
        "grainbreak default (peaks md=2, 26-conn, saddle merge, ratio from the data)": [],
        "grainbreak default markers, --no-merge": ["--no-merge"],
        "grainbreak peaks md=%d, 6-conn, --no-merge (skimage settings)" % a.min_distance: ["--markers", "peaks", "--min-distance", str(a.min_distance), "--connectivity", "6", "--no-merge"],
        "grainbreak spam's chain (h-maxima h=1, spam merge > 0.7; the default until 2026-12-25)": ["--markers", "h-maxima", "--no-merge", "--merge-over", "0.7"],
        # The real-sand recipe (crates/segment/README.md): how much the hand-mask convention
        # costs on a phantom whose truth is the unbiased (ISO-50) edge.
        "grainbreak default + --iso-level 0.4 (real-sand recipe)": ["--iso-level", "0.4"],
    }
    for k, (name, extra) in enumerate(configs.items()):
        p = os.path.join(a.out, f"grainbreak_labels_{k}.tif")
        runs[name] = (grainbreak_run(a.bin, a.grey, p, extra), p)

    keys = ["n_pred", "n_gt", "ari", "mean_iou", "frac_iou_gt_09", "frac_iou_gt_05", "sa50", "msa", "f1_50", "vi_split", "vi_merge", "n_split", "n_merged", "foreground_accuracy"]
    scores = {name: score(a.bin, p, a.gt) for name, (_, p) in runs.items()}
    names = list(runs)
    w = 14
    print()
    print("metric".ljust(22) + "".join(f"[{i}]".rjust(w) for i in range(len(names))))
    for key in keys:
        row = key.ljust(22)
        for n in names:
            v = scores[n][key]
            row += (f"{v:.4f}" if isinstance(v, float) else str(v)).rjust(w)
        print(row)
    for label, field in [("compute s", "compute_s"), ("end-to-end s", "total_s")]:
        print(label.ljust(22) + "".join(f"{runs[n][0][field]:.2f}".rjust(w) for n in names))
    sk = runs[names[0]][0]
    print()
    for i, n in enumerate(names):
        r = runs[n][0]
        extra = "" if i == 0 else f"  speed-up vs scikit-image: compute x{sk['compute_s'] / r['compute_s']:.1f}, end-to-end x{sk['total_s'] / r['total_s']:.1f} ({r['threads']} threads)"
        print(f"[{i}] {n}: threshold {r['threshold']:.1f}, {r['n_markers']} markers{extra}")
        print("     steps: " + ", ".join(f"{k} {v:.2f}" for k, v in r["steps_s"].items()))
    base = scores[names[0]]
    print()
    for n in names[1:]:
        s = scores[n]
        ok = all(s[k] >= base[k] for k in ("ari", "mean_iou", "frac_iou_gt_09"))
        print(f"accuracy bar (ARI, mean IoU, IoU>0.9 all >= scikit-image) for {n}: {'met' if ok else 'NOT met'}")
    d = runs[names[1]][0]
    ratio = sk["compute_s"] / d["compute_s"]
    print(f"speed bar (default whole pipeline >= 5x scikit-image, compute): x{ratio:.2f} {'met' if ratio >= 5 else 'NOT met'}"
          f" (end-to-end x{sk['total_s'] / d['total_s']:.2f}); load average now {os.getloadavg()}")
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump({"runs": {n: runs[n][0] for n in names}, "scores": scores}, f, indent=1)


if __name__ == "__main__":
    main()
