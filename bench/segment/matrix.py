"""Segmentation test matrix (issue 20): grainbreak's default `segment` against scikit-image's
standard pipeline with its best min_distance per volume, on volumes from gen2.py (a generator
independent of `grainbreak phantom`), plus a slice-relabelling test of `grainbreak stitch`.

For every case:
* gen2.py makes grey.tif / labels.tif (cached in OUT/<case>/ when the parameters match);
* grainbreak: `BIN segment grey.tif --out ... --json` with default options, timed end to end
  (process start to labels written);
* scikit-image (compare.py's pipeline: median 3, Otsu, fill holes, EDT, peak_local_max with
  exclude_border=False, watershed of -EDT with the mask): the shared steps run once, then
  peak_local_max + watershed + write for each min_distance of the sweep; its end-to-end time for
  a min_distance = read + shared steps + that min_distance's markers, watershed and write. The
  best min_distance is the one with the highest ARI against the truth (an oracle choice: the
  ceiling of a hand-tuned user);
* scores: `BIN score --json` (ARI over all voxels with pore as one more cluster; SA50 =
  TP / (TP + FP + FN) after one-to-one matching at IoU >= 0.5; fraction of truth grains with best
  IoU > 0.9; predicted grain count) and, in numpy, ARI over the union of the two foregrounds
  (voxels solid in truth or prediction) and R50 = fraction of truth grains matched one-to-one
  at IoU > 0.5.

Stitch test: a case's truth relabelled slice by slice (2D 4-connected pieces of each grain's
section via scipy.ndimage.label, random ids, 2 % of the sections dropped at random), then
`BIN stitch` with defaults and with `--weight iou`, scored the same way.

    python matrix.py --bin target/release/grainbreak --out bench/out/matrix [--cases base,small]
"""
import argparse
import datetime
import json
import os
import platform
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, HERE)
import gen2  # noqa: E402

MD_SWEEP = [2, 3, 5, 7, 9, 11, 13]

# name: (description, gen2 arguments). Defaults of gen2: voronoi, dense (shrink 0.80, contact
# 0.6), angularity 0.5, spread 0.15, blur 1, noise 0.08, no rings / drift / partial volume.
CASES = [
    ("base", "dense angular Voronoi, d 16", "--shape 64x192x192 --size 16"),
    ("small", "small grains d 9", "--shape 64x160x160 --size 9"),
    ("large", "large grains d 36", "--shape 96x256x256 --size 36"),
    ("elong3", "superellipsoids, aspect up to 3:1, dense", "--shape 64x192x192 --model superellipsoid --aspect 3 --size 16"),
    ("round", "rounded ellipsoids (p=2), aspect up to 1.5, dense", "--shape 64x192x192 --model superellipsoid --aspect 1.5 --angularity 0 --size 16"),
    ("faceted", "very angular, 80 % of faces in contact", "--shape 64x192x192 --size 16 --angularity 1 --contact 0.8"),
    ("sparse", "sparse (no contacts)", "--shape 64x192x192 --size 16 --packing sparse"),
    ("spread", "wide size spread (log-SD 0.5)", "--shape 80x224x224 --size 16 --spread 0.5"),
    ("blur2", "strong blur sigma 2", "--shape 64x192x192 --size 16 --blur 2"),
    ("noise30", "strong noise SD 0.30", "--shape 64x192x192 --size 16 --noise 0.30"),
    ("rings", "ring artefacts 0.25", "--shape 64x192x192 --size 16 --rings 0.25"),
    ("drift", "grey drift +-15 %", "--shape 64x192x192 --size 16 --drift 0.15"),
    ("pv2", "partial volume (2x render, averaged)", "--shape 64x192x192 --size 16 --supersample 2"),
    ("combo", "d 12, PV 2x, blur 1.5, noise 0.15, rings 0.1, drift 0.1", "--shape 64x192x192 --size 12 --supersample 2 --blur 1.5 --noise 0.15 --rings 0.1 --drift 0.1"),
    ("elong-combo", "aspect 3:1 + PV 2x, noise 0.15, drift 0.1", "--shape 64x192x192 --model superellipsoid --aspect 3 --size 16 --supersample 2 --noise 0.15 --drift 0.1"),
    # The description of its independent volume: 96 x 320 x 320, ~250 dense angular
    # faceted grains, every grain touching its neighbours.
    ("angular-large", "issue-like: dense very angular d 42, 80 % of faces in contact", "--shape 96x320x320 --size 42 --angularity 1 --contact 0.8"),
]
STITCH_CASES = ["base", "elong3", "angular-large"]
STITCH_VARIANTS = [("default", []), ("iou", ["--weight", "iou"])]


def gen_case(out_dir, gen_args, seed):
    args = gen_args.split() + ["--seed", str(seed), "--out", out_dir]
    a = gen2.build_parser().parse_args(args)
    pj = os.path.join(out_dir, "params.json")
    if os.path.exists(pj):
        with open(pj) as fh:
            old = json.load(fh)
        if old.get("params") == json.loads(json.dumps(vars(a))) and os.path.exists(os.path.join(out_dir, "labels.tif")):
            return old
    return gen2.main(args)


def run_grainbreak(binary, grey, out, threads=1):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    t = time.perf_counter()
    r = subprocess.run([binary, "segment", grey, "--out", out, "--json"], check=True, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    j = json.loads(r.stdout)
    return {"total_s": wall, "threads": j.get("threads"), "threshold": j.get("threshold"), "n_markers": j.get("n_markers"),
            "steps_s": {s["step"]: s["seconds"] for s in j.get("timings_s", [])}}


def run_skimage(grey_path, out_dir, sweep):
    t0 = time.perf_counter()
    grey = tifffile.imread(grey_path)
    t_read = time.perf_counter() - t0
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
    shared = t_read + sum(steps.values())
    runs = {}
    for md in sweep:
        t = time.perf_counter()
        coords = peak_local_max(dist, min_distance=md, exclude_border=False)
        markers = np.zeros(dist.shape, dtype=np.int32)
        order = np.lexsort(coords.T[::-1])
        markers[tuple(coords[order].T)] = np.arange(1, len(coords) + 1)
        t_mark = time.perf_counter() - t
        t = time.perf_counter()
        labels = watershed(-dist, markers, mask=mask)
        t_ws = time.perf_counter() - t
        t = time.perf_counter()
        p = os.path.join(out_dir, f"skimage_md{md}.tif")
        # zlib level 1, as grainbreak writes its labels (deflate "fast"): the same work.
        tifffile.imwrite(p, labels.astype(np.uint32), compression="zlib", compressionargs={"level": 1})
        t_write = time.perf_counter() - t
        runs[md] = {"path": p, "n_markers": int(len(coords)), "markers_s": t_mark, "watershed_s": t_ws, "write_s": t_write,
                    "total_s": shared + t_mark + t_ws + t_write}
    return {"threshold": float(thr), "read_s": t_read, "steps_s": steps, "runs": runs}


def gb_score(binary, pred, gt):
    r = subprocess.run([binary, "score", pred, gt, "--json"], check=True, capture_output=True, text=True,
                       env=dict(os.environ, RAYON_NUM_THREADS="1"))
    return json.loads(r.stdout)


def np_scores(pred, gt):
    """ARI over voxels solid in either volume, and one-to-one matches at IoU > 0.5 / 0.9."""
    pred = pred.astype(np.uint64, copy=False)
    gt = gt.astype(np.uint64, copy=False)
    m = (pred > 0) | (gt > 0)
    p, g = pred[m], gt[m]
    n = float(len(p))
    key = g * np.uint64(int(pred.max()) + 1) + p
    uk, cnt = np.unique(key, return_counts=True)
    cg = uk // np.uint64(int(pred.max()) + 1)
    cp = uk % np.uint64(int(pred.max()) + 1)
    c2 = lambda x: x * (x - 1) / 2.0  # noqa: E731
    cnt = cnt.astype(np.float64)
    gsz = np.bincount(g.astype(np.int64)).astype(np.float64)
    psz = np.bincount(p.astype(np.int64)).astype(np.float64)
    sij = c2(cnt).sum()
    si = c2(gsz).sum()
    sj = c2(psz).sum()
    exp = si * sj / c2(n)
    ari = (sij - exp) / (0.5 * (si + sj) - exp)
    sel = (cg > 0) & (cp > 0)
    inter = cnt[sel]
    ig, ip = cg[sel].astype(np.int64), cp[sel].astype(np.int64)
    iou = inter / (gsz[ig] + psz[ip] - inter)
    n_gt = int((gsz[1:] > 0).sum())
    tp50 = int((iou > 0.5).sum())  # pairs with IoU > 0.5 are one-to-one by construction
    best = np.zeros(len(gsz))
    np.maximum.at(best, ig, iou)
    # Recall among truth grains of at least 27 voxels (3^3): the generator's boxes cut some
    # grains to slivers of 1-20 voxels at the faces, below what any CT segmentation resolves.
    big = gsz[1:] >= 27
    r50_27 = float((best[1:][big] > 0.5).sum() / max(int(big.sum()), 1))
    return {"ari_fg_union": float(ari), "r50": tp50 / max(n_gt, 1), "r50_ge27": r50_27, "n_gt_ge27": int(big.sum()), "frac_iou_gt_09_np": float((best[1:][gsz[1:] > 0] > 0.9).mean()),
            "n_gt": n_gt, "n_pred": int((psz[1:] > 0).sum())}


def relabel_slices(truth, seed, drop=0.02):
    rng = np.random.default_rng(seed)
    out = np.zeros(truth.shape, dtype=np.uint32)
    sections = []  # (z, slice, mask) per 2D piece
    for z in range(truth.shape[0]):
        sl2 = truth[z]
        for lab_id, bb in enumerate(ndi.find_objects(sl2), start=1):
            if bb is None:
                continue
            cc, k = ndi.label(sl2[bb] == lab_id)
            for piece in range(1, k + 1):
                sections.append((z, bb, cc == piece))
    n = len(sections)
    ids = rng.permutation(n).astype(np.uint32) + 1
    dropped = rng.random(n) < drop
    for (z, bb, m), i, d in zip(sections, ids, dropped):
        if not d:
            out[z][bb][m] = i
    return out, {"n_sections": n, "n_dropped": int(dropped.sum())}


def fmt(v, nd=3):
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases", default="", help="comma-separated subset of case names")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-stitch", action="store_true")
    ap.add_argument("--repeat", type=int, default=0,
                    help="time both pipelines end to end this many more times, alternating (grainbreak, then "
                         "scikit-image at its best min_distance, compare.py's pipeline); the table's seconds become medians")
    ap.add_argument("--gb-threads", type=int, default=0,
                    help="also time grainbreak with this many threads (a second column; the scores are the 1-thread run's)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    want = set(filter(None, a.cases.split(",")))
    cases = [c for c in CASES if not want or c[0] in want]
    ver = subprocess.run([a.bin, "--version"], capture_output=True, text=True).stdout.strip()
    head = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "host": platform.node(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "skimage": skimage.__version__, "tifffile": tifffile.__version__, "grainbreak": ver, "bin": a.bin,
            "threads": {"RAYON_NUM_THREADS": "1", "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
            "md_sweep": MD_SWEEP}
    print(json.dumps(head), flush=True)
    results = []
    for name, desc, gargs in cases:
        d = os.path.join(a.out, name)
        os.makedirs(d, exist_ok=True)
        load0 = os.getloadavg()[0]
        gen = gen_case(d, gargs, a.seed)
        grey, gt = os.path.join(d, "grey.tif"), os.path.join(d, "labels.tif")
        truth = tifffile.imread(gt)
        gb_out = os.path.join(d, "grainbreak.tif")
        gb = run_grainbreak(a.bin, grey, gb_out)
        if a.gb_threads > 1:
            gbt_out = os.path.join(d, "grainbreak_threads.tif")
            gb["threads_run"] = run_grainbreak(a.bin, grey, gbt_out, a.gb_threads)
            same = np.array_equal(tifffile.imread(gbt_out), tifffile.imread(gb_out))
            gb["threads_run"]["same_labels"] = bool(same)
            os.remove(gbt_out)
        gb_s = gb_score(a.bin, gb_out, gt)
        gb_np = np_scores(tifffile.imread(gb_out), truth)
        sk = run_skimage(grey, d, MD_SWEEP)
        sk_scores = {}
        for md, r in sk["runs"].items():
            sk_scores[md] = gb_score(a.bin, r["path"], gt)
        best = max(MD_SWEEP, key=lambda md: (sk_scores[md]["ari"], -md))
        sk_np = np_scores(tifffile.imread(sk["runs"][best]["path"]), truth)
        for md, r in sk["runs"].items():  # keep only the best volume on disk
            if md != best:
                os.remove(r["path"])
        if a.repeat > 0:
            import compare  # noqa: E402 (bench/segment is on sys.path with matrix.py)
            gb_t, sk_t = [gb["total_s"]], [sk["runs"][best]["total_s"]]
            rep_out = os.path.join(d, "repeat.tif")
            for _ in range(a.repeat):
                gb_t.append(run_grainbreak(a.bin, grey, rep_out)["total_s"])
                os.remove(rep_out)
                sk_t.append(compare.skimage_pipeline(grey, rep_out, best)["total_s"])
                os.remove(rep_out)
            gb["total_s_runs"], gb["total_s"] = gb_t, float(np.median(gb_t))
            sk["runs"][best]["total_s_runs"] = sk_t
            sk["runs"][best]["total_s"] = float(np.median(sk_t))
        res = {"case": name, "desc": desc, "gen_args": gargs, "shape": list(truth.shape), "gen": {k: gen[k] for k in (
            "n_grains", "solid_fraction", "fraction_touching", "d_eq_vox_mean_interior", "d_eq_vox_p5_p95_interior", "model_info")},
            "grainbreak": {"run": gb, "score": gb_s, "np": gb_np},
            "skimage": {"threshold": sk["threshold"], "read_s": sk["read_s"], "steps_s": sk["steps_s"], "best_md": best,
                        "sweep": {md: {**{k: v for k, v in sk["runs"][md].items() if k != "path"},
                                       "ari": sk_scores[md]["ari"], "sa50": sk_scores[md]["sa50"],
                                       "frac_iou_gt_09": sk_scores[md]["frac_iou_gt_09"], "n_pred": sk_scores[md]["n_pred"]}
                                  for md in MD_SWEEP},
                        "score": sk_scores[best], "np": sk_np, "total_s": sk["runs"][best]["total_s"]},
            "load_avg_1min": [load0, os.getloadavg()[0]]}
        results.append(res)
        s, k = gb_s, sk_scores[best]
        print(f"{name}: truth {s['n_gt']} | gb ARI {s['ari']:.4f} SA50 {s['sa50']:.3f} IoU>.9 {s['frac_iou_gt_09']:.3f} n {s['n_pred']} "
              f"{gb['total_s']:.2f}s | sk md {best} ARI {k['ari']:.4f} SA50 {k['sa50']:.3f} IoU>.9 {k['frac_iou_gt_09']:.3f} "
              f"n {k['n_pred']} {res['skimage']['total_s']:.2f}s | sweep ARI " +
              " ".join(f"{md}:{sk_scores[md]['ari']:.4f}" for md in MD_SWEEP) + f" | load {load0:.2f}", flush=True)
        with open(os.path.join(a.out, "results.json"), "w") as fh:
            json.dump({"head": head, "cases": results}, fh, indent=1)

    stitch = []
    if not a.no_stitch:
        for name in STITCH_CASES:
            if not any(c[0] == name for c in cases):
                continue
            d = os.path.join(a.out, name)
            gt = os.path.join(d, "labels.tif")
            truth = tifffile.imread(gt)
            sl, info = relabel_slices(truth, a.seed + 1000)
            slp = os.path.join(d, "slices_relabelled.tif")
            tifffile.imwrite(slp, sl, compression="zlib")
            for variant, extra in STITCH_VARIANTS:
                outp = os.path.join(d, f"stitched_{variant}.tif")
                t = time.perf_counter()
                r = subprocess.run([a.bin, "stitch", slp, "--out", outp, "--json"] + extra, check=True, capture_output=True,
                                   text=True, env=dict(os.environ, RAYON_NUM_THREADS="1"))
                wall = time.perf_counter() - t
                try:
                    sj = json.loads(r.stdout)
                except json.JSONDecodeError:
                    sj = {"stdout": r.stdout[-2000:]}
                sc = gb_score(a.bin, outp, gt)
                npsc = np_scores(tifffile.imread(outp), truth)
                rec = {"case": name, "variant": variant, **info, "n_gt": sc["n_gt"], "n_pred": sc["n_pred"],
                       "lost_frac": (sc["n_gt"] - sc["n_pred"]) / sc["n_gt"], "ari": sc["ari"], "sa50": sc["sa50"],
                       "frac_iou_gt_05": sc["frac_iou_gt_05"], "frac_iou_gt_09": sc["frac_iou_gt_09"], "n_merged": sc["n_merged"],
                       "n_split": sc["n_split"], "r50": npsc["r50"], "r50_ge27": npsc["r50_ge27"], "n_gt_ge27": npsc["n_gt_ge27"], "ari_fg_union": npsc["ari_fg_union"], "seconds": wall,
                       "stitch_json": sj}
                stitch.append(rec)
                print(f"stitch {name} {variant}: {info['n_sections']} sections, {info['n_dropped']} dropped; grains {sc['n_pred']} for "
                      f"{sc['n_gt']} ({100 * rec['lost_frac']:.1f} % fewer), ARI {sc['ari']:.4f}, SA50 {sc['sa50']:.3f}, "
                      f"R50 {npsc['r50']:.3f} (>= 27 vox {npsc['r50_ge27']:.3f} of {npsc['n_gt_ge27']}), merged {sc['n_merged']}, split {sc['n_split']}, {wall:.2f}s", flush=True)
    head["finished"] = datetime.datetime.now().isoformat(timespec="seconds")
    with open(os.path.join(a.out, "results.json"), "w") as fh:
        json.dump({"head": head, "cases": results, "stitch": stitch}, fh, indent=1)

    # markdown tables
    tcol = a.gb_threads > 1
    lines = ["| case | truth grains | gb ARI | gb SA50 | gb IoU>0.9 | gb count | gb s | sk best md | sk ARI | sk SA50 | sk IoU>0.9 | sk count | sk s | speed ratio |"
             + (f" gb s, {a.gb_threads} threads | ratio |" if tcol else ""),
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if tcol else "")]
    for r in results:
        g, k = r["grainbreak"]["score"], r["skimage"]["score"]
        gs, ks = r["grainbreak"]["run"]["total_s"], r["skimage"]["total_s"]
        extra = ""
        if tcol:
            tr = r["grainbreak"]["run"]["threads_run"]
            extra = f" {tr['total_s']:.2f}{'' if tr['same_labels'] else ' (labels differ!)'} | x{ks / tr['total_s']:.1f} |"
        lines.append(f"| {r['case']} | {g['n_gt']} | {g['ari']:.4f} | {g['sa50']:.3f} | {g['frac_iou_gt_09']:.3f} | {g['n_pred']} | {gs:.2f} | "
                     f"{r['skimage']['best_md']} | {k['ari']:.4f} | {k['sa50']:.3f} | {k['frac_iou_gt_09']:.3f} | {k['n_pred']} | {ks:.2f} | x{ks / gs:.1f} |" + extra)
    lines += ["", "| case | gb ARI fg-union | gb R50 | sk ARI fg-union | sk R50 | gb fg accuracy | sk fg accuracy |", "|---|---|---|---|---|---|---|"]
    for r in results:
        g, k = r["grainbreak"], r["skimage"]
        lines.append(f"| {r['case']} | {g['np']['ari_fg_union']:.4f} | {g['np']['r50']:.3f} | {k['np']['ari_fg_union']:.4f} | {k['np']['r50']:.3f} | "
                     f"{g['score']['foreground_accuracy']:.4f} | {k['score']['foreground_accuracy']:.4f} |")
    if stitch:
        lines += ["", "| stitch case | stitch options | sections | dropped | truth grains | stitched grains | fewer | ARI | SA50 | R50 | R50 >= 27 vox | merged | split |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in stitch:
            lines.append(f"| {s['case']} | {s['variant']} | {s['n_sections']} | {s['n_dropped']} | {s['n_gt']} | {s['n_pred']} | {100 * s['lost_frac']:.1f} % | "
                         f"{s['ari']:.4f} | {s['sa50']:.3f} | {s['r50']:.3f} | {s['r50_ge27']:.3f} | {s['n_merged']} | {s['n_split']} |")
    txt = "\n".join(lines)
    with open(os.path.join(a.out, "table.md"), "w") as fh:
        fh.write(txt + "\n")
    print(txt)


if __name__ == "__main__":
    main()
