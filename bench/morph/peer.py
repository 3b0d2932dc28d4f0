"""Peer side of bench/morph/run.sh: scikit-image and PoreSpy on the same inputs as grainbreak.

  peer.py measure LABELS.tif [--smooth SIGMA]   -> JSON: seconds, per-label area/volume/axes
  peer.py boxcount MASK.tif (--sizes 10,14,... | --bins N) [--repeat R]
                                                -> JSON: seconds (fastest of R), sizes, counts
  peer.py time [--repeat R] CMD ...             -> JSON: wall and CPU seconds of CMD (fastest of R)
  peer.py pad MASK_IN MASK_OUT | grain LABELS MASK_OUT | padraw RAW ZxYxX MASK_OUT

measure: for every label (scipy.ndimage.find_objects crops), optional Gaussian pre-smoothing
of the 0/1 crop (spam's recipe), skimage.measure.marching_cubes(level 0.5, padded by the
kernel radius + 1) + mesh_surface_area, then skimage.measure.regionprops on the label volume
(area, centroid, inertia tensor eigenvalues, axis lengths) - the work `grainbreak measure`
does without box counting. Single process, as the libraries run.
"""
import json
import sys
import time

import numpy as np
import tifffile
from scipy import ndimage
from skimage import measure


def cmd_measure(path, sigma):
    labels = tifffile.imread(path)
    t0, c0 = time.perf_counter(), time.process_time()
    slices = ndimage.find_objects(labels)
    out = {}
    margin = int(4 * sigma + 0.5) + 2 if sigma > 0 else 1
    for i, sl in enumerate(slices):
        if sl is None:
            continue
        lab = i + 1
        crop = (labels[sl] == lab).astype(np.float32)
        crop = np.pad(crop, margin)
        if sigma > 0:
            crop = ndimage.gaussian_filter(crop, sigma)
        if crop.max() <= 0.5:
            crop = np.pad((labels[sl] == lab).astype(np.float32), margin)
        verts, faces, _, _ = measure.marching_cubes(crop, 0.5)
        area = measure.mesh_surface_area(verts, faces)
        out[lab] = {"area_vox2": float(area)}
    props = measure.regionprops(labels)
    for p in props:
        d = out.setdefault(p.label, {})
        d["n_voxels"] = int(p.area)
        d["centroid"] = [float(c) for c in p.centroid]
        d["inertia_eigvals"] = [float(c) for c in p.inertia_tensor_eigvals]
        d["major_axis_vox"] = float(p.axis_major_length)
        d["minor_axis_vox"] = float(p.axis_minor_length)
    t1 = time.perf_counter()
    cpu = time.process_time() - c0
    print(json.dumps({"seconds": t1 - t0, "cpu_seconds": cpu, "n_labels": len(out), "labels": out}))


def cmd_boxcount(path, bins, repeat):
    """PoreSpy's boxcount, timed alone (the file is read first); `bins` is either a list of
    sizes or PoreSpy's own `bins=N` (N log-spaced sizes from 10 voxels to the smallest extent).
    The fastest of `repeat` calls is reported, as for grainbreak."""
    import porespy as ps

    ps.settings.tqdm["disable"] = True
    im = tifffile.imread(path) > 0
    best = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        r = ps.metrics.boxcount(im, bins=bins)
        t = (time.perf_counter() - t0, time.process_time() - c0)
        best = t if best is None else (min(best[0], t[0]), min(best[1], t[1]))
    print(json.dumps({"seconds": best[0], "cpu_seconds": best[1], "repeat": repeat,
                      "porespy": ps.__version__, "shape": list(im.shape),
                      "sizes": [int(s) for s in r.size], "counts": [int(c) for c in r.count]}))


def opt(name, default=None):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


if __name__ == "__main__":
    if sys.argv[1] == "measure":
        sigma = float(sys.argv[sys.argv.index("--smooth") + 1]) if "--smooth" in sys.argv else 0.0
        cmd_measure(sys.argv[2], sigma)
    elif sys.argv[1] == "boxcount":
        sizes = opt("--sizes")
        bins = [int(s) for s in sizes.split(",")] if sizes else int(opt("--bins", "10"))
        cmd_boxcount(sys.argv[2], bins, int(opt("--repeat", "1")))
    elif sys.argv[1] == "time":
        # time [--repeat R] CMD ...: wall and CPU seconds (user + system, all threads) of a
        # command; the fastest of R runs (each run's own CPU time, not the running total).
        import os
        import subprocess

        args = sys.argv[2:]
        repeat = 1
        if args[0] == "--repeat":
            repeat, args = int(args[1]), args[2:]
        best = None
        for _ in range(repeat):
            t0 = time.perf_counter()
            pr = subprocess.Popen(args, stdout=subprocess.DEVNULL)
            _, status, ru = os.wait4(pr.pid, 0)
            wall = time.perf_counter() - t0
            code = os.waitstatus_to_exitcode(status)
            if code != 0:
                sys.exit(f"{args[0]} failed with status {code}")
            cpu = ru.ru_utime + ru.ru_stime
            best = (wall, cpu) if best is None else (min(best[0], wall), min(best[1], cpu))
        print(json.dumps({"wall": best[0], "cpu": best[1], "repeat": repeat}))
    elif sys.argv[1] == "grain":
        # grain LABELS_IN MASK_OUT: the largest grain cropped to its bounding box, padded as
        # in "pad" below.
        labels = tifffile.imread(sys.argv[2])
        lab = int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
        sl = ndimage.find_objects((labels == lab).astype(np.uint8))[0]
        im = labels[sl] == lab
        tifffile.imwrite(sys.argv[3], np.pad(im, ((0, 1), (0, 1), (0, 1))).astype(np.uint8))
    elif sys.argv[1] == "pad":
        # pad MASK_IN MASK_OUT: binary of labels > 0 with one empty layer on the far faces, so
        # PoreSpy's truncated edge boxes and grainbreak's see the same background.
        im = tifffile.imread(sys.argv[2]) > 0
        tifffile.imwrite(sys.argv[3], np.pad(im, ((0, 1), (0, 1), (0, 1))).astype(np.uint8))
    elif sys.argv[1] == "padraw":
        # padraw RAW ZxYxX MASK_OUT: a u8 raw binary volume (non-zero = object) as a TIFF,
        # padded like "pad".
        shape = tuple(int(n) for n in sys.argv[3].split("x"))
        im = np.fromfile(sys.argv[2], dtype=np.uint8).reshape(shape) > 0
        tifffile.imwrite(sys.argv[4], np.pad(im, ((0, 1), (0, 1), (0, 1))).astype(np.uint8))
    else:
        sys.exit("usage: peer.py measure|boxcount|time|pad|grain|padraw ...")
