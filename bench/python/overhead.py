"""Overhead of the Python package against the CLI on the same work: segment and measure of
the same phantom volume, both with the same thread count, alternating, in one invocation.

The CLI's time is its own computation (segment: total minus its read and write steps, from
--json; measure: compute_seconds from --json), so file I/O and process start-up are not
counted against the CLI. The Python time is the whole call: copying the array in (once),
releasing the GIL, the computation, handing the labels back (no copy) and building the
table. Prints each repeat, the medians and the ratio.

    python bench/python/overhead.py --bin target/release/grainbreak [--shape 96x256x256]
"""
import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import grainbreak as gb


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--shape", default="96x256x256")
    ap.add_argument("--grains", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    ph = gb.phantom(shape=a.shape, grains=a.grains, seed=1)
    grey, sp = ph["grey"], ph["spacing_m"]
    gb.write_volume(tmp / "grey.tif", grey, sp)
    env = {"RAYON_NUM_THREADS": str(a.threads), "PATH": "/usr/bin:/bin"}
    rows = []
    for k in range(a.repeats):
        # CLI
        j = json.loads(subprocess.run([a.bin, "segment", str(tmp / "grey.tif"), "--out", str(tmp / "l.tif"),
                                       "--json"], check=True, capture_output=True, text=True, env=env).stdout)
        io = sum(t["seconds"] for t in j["timings_s"] if t["step"] in ("read", "write"))
        cli_seg = j["total_s"] - io
        m = json.loads(subprocess.run([a.bin, "measure", str(tmp / "l.tif"), "--out", str(tmp / "m.csv"),
                                       "--json"], check=True, capture_output=True, text=True, env=env).stdout)
        cli_meas = m["compute_seconds"]
        # Python
        t = time.perf_counter()
        labels = gb.segment(grey, sp, threads=a.threads)
        py_seg = time.perf_counter() - t
        t = time.perf_counter()
        table = gb.measure(labels, sp, threads=a.threads)
        py_meas = time.perf_counter() - t
        assert labels.max() == j["n_grains"] and len(table) == m["n_grains"]
        rows.append((cli_seg, py_seg, cli_meas, py_meas))
        print(f"repeat {k + 1}: segment CLI {cli_seg:.3f} s, Python {py_seg:.3f} s; "
              f"measure CLI {cli_meas:.3f} s, Python {py_meas:.3f} s")
    med = [statistics.median(r[i] for r in rows) for i in range(4)]
    cli_total, py_total = med[0] + med[2], med[1] + med[3]
    print(f"volume {a.shape} u16 ({grey.nbytes / 1e6:.1f} MB), {j['n_grains']} grains, "
          f"{a.threads} threads, {a.repeats} repeats (medians)")
    print(f"segment  CLI {med[0]:.3f} s  Python {med[1]:.3f} s  ratio Python/CLI {med[1] / med[0]:.3f}")
    print(f"measure  CLI {med[2]:.3f} s  Python {med[3]:.3f} s  ratio Python/CLI {med[3] / med[2]:.3f}")
    print(f"both     CLI {cli_total:.3f} s  Python {py_total:.3f} s  ratio Python/CLI {py_total / cli_total:.3f} "
          f"(overhead {100 * (py_total / cli_total - 1):+.1f} %)")


if __name__ == "__main__":
    main()
