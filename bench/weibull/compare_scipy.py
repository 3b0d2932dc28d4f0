"""Peer comparison: grainbreak weibull vs scipy.stats.weibull_min.fit(floc=0).

Usage (from the repository root):
    python3 bench/weibull/compare_scipy.py [CSV] [--column NAME] [--synthetic]
Creates bench/.venv with scipy if missing, builds nothing: it runs the grainbreak binary
found in $GRAINBREAK, else target/release/grainbreak, else target/debug/grainbreak.
Default CSV: ../shared/data/glass-fibre-strength (63 strengths) when present, else a
seeded synthetic Weibull(m=3.15, sigma0=10) sample of 500 strengths written to bench/out
(also with --synthetic).
Prints both fits side by side and the wall-time ratio of the two fits (each timed over
repeated runs in this one invocation, process start-up included for grainbreak).
"""
import json, os, subprocess, sys, time, venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VENV = ROOT / "bench" / ".venv"


def ensure_venv():
    py = VENV / "bin" / "python"
    if not py.exists():
        venv.create(VENV, with_pip=True)
        subprocess.check_call([str(py), "-m", "pip", "install", "-q", "scipy", "numpy"])
    if Path(sys.prefix).resolve() != VENV.resolve():
        os.execv(str(py), [str(py), __file__, *sys.argv[1:]])


ensure_venv()
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402


def grainbreak_bin():
    for c in [os.environ.get("GRAINBREAK"), ROOT / "target/release/grainbreak", ROOT / "target/debug/grainbreak"]:
        if c and Path(c).exists():
            return str(c)
    sys.exit("grainbreak binary not found: cargo build --release -p grainbreak, or set GRAINBREAK")


def main():
    args = sys.argv[1:]
    column = None
    if "--column" in args:
        i = args.index("--column")
        column = args[i + 1]
        del args[i:i + 2]
    synthetic = "--synthetic" in args
    args = [a for a in args if a != "--synthetic"]
    glass = ROOT.parent / "shared/data/glass-fibre-strength/smith_naylor_1987_glass_fibre_strength.csv"
    if args:
        csv = Path(args[0])
    else:
        if glass.exists() and not synthetic:
            csv = glass
        else:
            out = ROOT / "bench/out"
            out.mkdir(parents=True, exist_ok=True)
            csv = out / "synthetic_weibull_500.csv"
            x = stats.weibull_min.rvs(3.15, scale=10.0, size=500, random_state=np.random.default_rng(1))
            np.savetxt(csv, x, header="strength_mpa", comments="", fmt="%.6f")
    gb = grainbreak_bin()
    cmd = [gb, "weibull", str(csv), "--no-ci", "--json"] + (["--column", column] if column else [])
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True).stdout)
    t_gb = (time.perf_counter() - t0) / reps

    import csv as csvmod
    with open(csv) as f:
        rows = list(csvmod.DictReader(f))
    col = column or res["input"].split('"')[1]
    x = np.array([float(r[col]) for r in rows])
    t0 = time.perf_counter()
    for _ in range(reps):
        m, _, s = stats.weibull_min.fit(x, floc=0)
    t_sp = (time.perf_counter() - t0) / reps

    print(f"data: {csv} (n = {len(x)}, column {col!r})")
    print(f"{'':12}{'grainbreak':>22}{'scipy':>22}{'rel. diff':>12}")
    print(f"{'m':12}{res['m']:>22.12f}{m:>22.12f}{abs(res['m'] - m) / m:>12.2e}")
    print(f"{'sigma0':12}{res['sigma0']:>22.12f}{s:>22.12f}{abs(res['sigma0'] - s) / s:>12.2e}")
    ll_gb = stats.weibull_min.logpdf(x, res["m"], scale=res["sigma0"]).sum()
    ll_sp = stats.weibull_min.logpdf(x, m, scale=s).sum()
    print(f"{'log-lik':12}{ll_gb:>22.12f}{ll_sp:>22.12f}   (higher is better)")
    print(f"time per fit: grainbreak {t_gb * 1e3:.2f} ms (whole process), scipy {t_sp * 1e3:.2f} ms (in-process); "
          f"ratio scipy/grainbreak = {t_sp / t_gb:.2f}")


main()
