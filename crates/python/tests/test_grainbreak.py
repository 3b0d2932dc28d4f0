"""pytest suite of the Python package: agreement with the command line on the same inputs,
analytic and published values, and every kind of bad input.

The CLI binary is $GRAINBREAK_BIN or target/release/grainbreak of this checkout (built by
`cargo test --release`, which .ci/run runs first).
"""

import csv
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import grainbreak as gb

ROOT = Path(__file__).resolve().parents[3]
SHARED = ROOT.parent / "shared" / "data"
BIN = Path(os.environ.get("GRAINBREAK_BIN", ROOT / "target" / "release" / "grainbreak"))


def cli(*args):
    if not BIN.exists():
        pytest.fail(f"{BIN} not built: run cargo build --release -p grainbreak first")
    r = subprocess.run([str(BIN), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def ph():
    return gb.phantom(shape="40x96x96", grains=12, seed=5, voxel_size="20um")


@pytest.fixture(scope="module")
def ph_dir(tmp_path_factory, ph):
    d = tmp_path_factory.mktemp("phantom")
    cli("phantom", "--out", d, "--shape", "40x96x96", "--grains", 12, "--seed", 5,
        "--voxel-size", "20um", "--json")
    return d


# ---------------------------------------------------------------- volumes and spacing

def test_tiff_round_trip_keeps_values_and_spacing(tmp_path):
    rng = np.random.default_rng(1)
    for dtype in (np.uint8, np.uint16, np.uint32, np.float32):
        a = (rng.random((5, 7, 9)) * 200).astype(dtype)
        p = tmp_path / f"v_{np.dtype(dtype).name}.tif"
        gb.write_volume(p, a, (2e-5, 1e-5, 1e-5))
        b, sp = gb.read_volume(p)
        assert b.dtype == a.dtype and b.shape == a.shape
        assert np.array_equal(a, b)
        assert sp == pytest.approx((2e-5, 1e-5, 1e-5), rel=1e-6)


def test_zarr_round_trip_keeps_values_and_spacing(tmp_path):
    a = np.arange(40 * 50 * 60, dtype=np.uint16).reshape(40, 50, 60)
    p = tmp_path / "v.zarr"
    gb.write_volume(p, a, (2e-5, 1e-5, 1e-5))
    assert (p / "zarr.json").exists() and (p / "0" / "zarr.json").exists()
    b, sp = gb.read_volume(p)
    assert b.dtype == np.uint16 and np.array_equal(a, b)
    assert sp == pytest.approx((2e-5, 1e-5, 1e-5), rel=1e-12)


def test_read_volume_voxel_size_override_and_missing_warning(tmp_path):
    p = tmp_path / "v.raw"
    np.arange(2 * 3 * 4, dtype=np.uint16).tofile(p)
    with pytest.warns(UserWarning, match="no voxel size"):
        a, sp = gb.read_volume(p, shape="2x3x4", dtype="u16")
    assert a.shape == (2, 3, 4) and a[1, 2, 3] == 23 and sp == (1.0, 1.0, 1.0)
    a, sp = gb.read_volume(p, shape="2x3x4", dtype="u16", voxel_size="5um")
    assert sp == pytest.approx((5e-6,) * 3)


def test_phantom_equals_the_cli_phantom(ph, ph_dir):
    grey, sp = gb.read_volume(ph_dir / "grey.tif")
    labels, _ = gb.read_volume(ph_dir / "labels.tif")
    assert np.array_equal(grey, ph["grey"]) and np.array_equal(labels, ph["labels"])
    assert sp == pytest.approx(ph["spacing_m"])
    assert ph["summary"]["n_grains"] == len(ph["grains"]["d_eq_m"]) == 12


# ---------------------------------------------------------------- segment, score, measure

def test_segment_equals_the_cli_labels(ph, ph_dir, tmp_path):
    out = tmp_path / "cli_labels.tif"
    j = json.loads(cli("segment", ph_dir / "grey.tif", "--out", out, "--json", "--median-size", 3))
    cli_labels, _ = gb.read_volume(out)
    labels, summary = gb.segment(ph["grey"], ph["spacing_m"], median_size=3, return_summary=True)
    assert labels.dtype == np.uint32
    assert np.array_equal(labels, cli_labels)
    assert summary["n_grains"] == j["n_grains"] == labels.max()
    assert summary["thresholds"] == j["thresholds"]


def test_segment_options_change_the_result_as_on_the_cli(ph, ph_dir, tmp_path):
    out = tmp_path / "peaks.tif"
    cli("segment", ph_dir / "grey.tif", "--out", out, "--markers", "peaks", "--min-distance", 4,
        "--no-merge")
    cli_labels, _ = gb.read_volume(out)
    labels = gb.segment(ph["grey"], ph["spacing_m"], markers="peak-local-max", min_distance=4, no_merge=True)
    assert np.array_equal(labels, cli_labels)


def test_segment_is_deterministic_across_threads_and_memory_orders(ph):
    g = ph["grey"]
    a = gb.segment(g, ph["spacing_m"], threads=1)
    b = gb.segment(g, ph["spacing_m"], threads=2)
    assert np.array_equal(a, b)
    # A Fortran-ordered copy and a negative-stride view are read in (z, y, x) order.
    f = np.asfortranarray(g)
    assert np.array_equal(gb.segment(f, ph["spacing_m"]), a)
    flipped = g[:, ::-1, :]
    assert np.array_equal(gb.segment(flipped, ph["spacing_m"]),
                          gb.segment(np.ascontiguousarray(flipped), ph["spacing_m"]))


def test_score_matches_the_cli(ph, ph_dir):
    labels = gb.segment(ph["grey"], ph["spacing_m"])
    s = gb.score(labels, ph["labels"])
    perfect = gb.score(ph["labels"], ph["labels"])
    assert perfect["ari"] == pytest.approx(1.0) and perfect["sa50"] == pytest.approx(1.0)
    gb.write_volume(ph_dir / "py_labels.tif", labels, ph["spacing_m"])
    j = json.loads(cli("score", ph_dir / "py_labels.tif", ph_dir / "labels.tif", "--json"))
    for k in ("ari", "sa50", "n_pred", "n_gt", "vi_split", "vi_merge"):
        assert s[k] == j[k], k


def test_measure_equals_the_cli_table(ph, ph_dir, tmp_path):
    table = gb.measure(ph["labels"], ph["spacing_m"], grey=ph["grey"])
    out = tmp_path / "m.csv"
    cli("measure", ph_dir / "labels.tif", "--out", out, "--grey", ph_dir / "grey.tif")
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert list(table.keys()) == list(rows[0].keys())
    assert len(table) == len(rows) == 12
    for i, r in enumerate(rows):
        for k, text in r.items():
            v = table[k][i]
            if text in ("true", "false"):
                assert bool(v) == (text == "true"), k
            elif text == "":
                assert not np.isfinite(v), k
            elif "e" in text or k in ("label", "n_voxels", "euler"):
                assert v == float(text), k  # full precision in the CSV: exact
            else:
                assert abs(v - float(text)) <= 5e-7, k  # ratios: 6 decimals in the CSV


def test_measure_of_a_ball_is_analytic():
    # A digital ball of radius 20 voxels: d_eq from the voxel count is (6V/pi)^(1/3).
    z, y, x = np.mgrid[-24:25, -24:25, -24:25]
    ball = ((x * x + y * y + z * z) <= 20 ** 2).astype(np.uint32)
    t = gb.measure(ball, 1e-5)
    v = ball.sum() * 1e-15
    assert t["volume_m3"][0] == pytest.approx(v)
    assert t["d_eq_m"][0] == pytest.approx((6 * v / math.pi) ** (1 / 3), rel=1e-9)
    assert t["d_eq_m"][0] == pytest.approx(40e-5, rel=0.01)
    assert t["ei"][0] > 0.97 and t["fi"][0] > 0.97 and 0.95 < t["si"][0] <= 1.0


def test_measure_table_to_pandas(ph):
    pd = pytest.importorskip("pandas")
    df = gb.measure(ph["labels"], ph["spacing_m"]).to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 12 and "d_eq_m" in df.columns


def test_fractal_of_a_solid_cube_is_three():
    r = gb.fractal(np.ones((32, 32, 32), dtype=bool))
    assert r["fd"] == pytest.approx(3.0, abs=1e-9)


# ---------------------------------------------------------------- crush

@pytest.fixture(scope="module")
def grain(ph):
    return gb.mesh(ph["labels"], 1, ph["spacing_m"], smooth=1.0)


def test_crush_equals_the_cli(grain, tmp_path):
    v, f = grain
    stl = tmp_path / "grain.stl"
    # Through the CLI's own mesh writer: measure --meshes writes what mesh() returns.
    write_binary_stl(stl, v, f)
    v2, f2 = gb.read_mesh(stl)
    j = json.loads(cli("crush", stl, "--out", tmp_path / "c", "--blocks", 30, "--seed", 2,
                       "--threads", 1, "--json"))
    r = gb.crush(v2, f2, blocks=30, seed=2, threads=1)
    for k in ("peak_force_n", "sigma_f_pa", "d_platen_m", "steps", "n_broken", "n_fragments"):
        assert r.summary[k] == j[k], k
    with open(tmp_path / "c" / "force_displacement.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(r.curve) == len(rows)
    assert [float(x["force_top_n"]) for x in rows] == list(r.curve["force_top_n"])
    assert len(r.fragment_meshes) == r.summary["n_fragments"] == len(r.fragments)
    vol = sum(mesh_volume(*m) for m in r.fragment_meshes)
    assert vol == pytest.approx(float(np.sum(r.fragments["volume_m3"])), rel=1e-6)


def test_crush_parameters_take_study_toml_names(grain):
    v, f = grain
    a = gb.crush(v, f, blocks=20, seed=1, threads=1, section="pfc")
    b = gb.crush(v, f, blocks=20, seed=1, threads=1, section="pfc", bond_radius_multiplier=0.5)
    # pfc bond radius = pb_rmul (bond_radius_multiplier) x min(R1, R2): the thinner bonds
    # break at a lower force (38.5 N and 5.0 N here).
    assert b.peak_force_n < a.peak_force_n
    assert b.summary["params"]["bond_radius_multiplier"] == 0.5


def test_crush_is_deterministic_across_threads(grain):
    v, f = grain
    a = gb.crush(v, f, blocks=20, seed=4, threads=1)
    b = gb.crush(v, f, blocks=20, seed=4, threads=2)
    assert a.summary["peak_force_n"] == b.summary["peak_force_n"]
    assert list(a.curve["force_top_n"]) == list(b.curve["force_top_n"])


def test_crush_releases_the_gil_and_reports_progress(grain):
    v, f = grain
    seen = []
    done = threading.Event()

    def work():
        gb.crush(v, f, blocks=30, seed=1, threads=1, progress=lambda s, x: seen.append(x))
        done.set()

    t = threading.Thread(target=work)
    t.start()
    ticks = 0
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    assert ticks > 20, "the main thread did not run while crushing"
    assert seen and all(0.0 <= x <= 1.0 for x in seen)


def test_a_progress_exception_stops_the_crush_and_is_raised(grain):
    v, f = grain

    def stop(stage, x):
        if x is not None and x > 0.01:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        gb.crush(v, f, blocks=30, seed=1, threads=1, progress=stop)

    def bad(stage, x):
        raise ValueError("from the callback")

    with pytest.raises(ValueError, match="from the callback"):
        gb.crush(v, f, blocks=30, seed=1, threads=1, progress=bad)
    with pytest.raises(ValueError, match="from the callback"):
        gb.segment(np.zeros((8, 16, 16), np.uint8) + 1, 1e-5, progress=bad)


def test_ctrl_c_stops_a_crush_soon(grain):
    import signal

    v, f = grain
    t0 = time.time()
    full = gb.crush(v, f, blocks=120, seed=1, threads=1)
    full_s = time.time() - t0
    timer = threading.Timer(0.2 * full_s, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.time()
    with pytest.raises(KeyboardInterrupt):
        gb.crush(v, f, blocks=120, seed=1, threads=1)
    timer.join()
    assert full.summary["steps"] > 0
    # SIGINT at 20 % of the run; the stop comes at the next progress point (loaded CI
    # machines stretch both runs alike, so the bound is relative).
    assert time.time() - t0 < 0.8 * full_s, "the crush ran on after Ctrl-C"


def test_a_panic_is_a_grainbreak_error():
    with pytest.raises(gb.GrainbreakError, match="internal error"):
        gb._native._panic_for_test()


# ---------------------------------------------------------------- statistics

def test_weibull_glass_fibre_reference():
    path = SHARED / "glass-fibre-strength" / "smith_naylor_1987_glass_fibre_strength.csv"
    if not path.exists():
        pytest.skip(f"{path} not present")
    with open(path) as f:
        x = [float(r["strength"]) for r in csv.DictReader(f)]
    w = gb.weibull(x, method="mle")
    assert f"{w['m']:.3f} {w['sigma0']:.3f}" == "5.782 1.628"
    j = json.loads(cli("weibull", path, "--column", "strength", "--json"))
    assert w["m"] == j["m"] and w["sigma0"] == j["sigma0"]
    assert w["points"] == j["points"]


def test_weibull_of_exact_quantiles():
    # Strengths at the Hazen quantiles of m = 4, sigma0 = 50: lsq on them recovers both.
    n = 40
    ps = 1 - (np.arange(1, n + 1) - 0.5) / n
    s = 50 * (-np.log(ps)) ** (1 / 4)
    w = gb.weibull(s, method="lsq", ps="hazen", no_ci=True)
    assert w["m"] == pytest.approx(4.0, rel=1e-9) and w["sigma0"] == pytest.approx(50.0, rel=1e-9)


def test_fit_linear_and_exponential_are_exact_on_exact_data():
    x = np.linspace(0, 2, 11)
    lin = gb.fit(x, 3 + 2 * x, "linear")
    assert lin["a"] == pytest.approx(3) and lin["b"] == pytest.approx(2) and lin["r2"] == pytest.approx(1)
    e = gb.fit(x, 1.5 * np.exp(0.7 * x), "exp")
    assert e["a"] == pytest.approx(1.5, rel=1e-6) and e["b"] == pytest.approx(0.7, rel=1e-6)
    allf = gb.fit(x, 3 + 2 * x)
    assert set(allf) >= {"linear", "exp", "power"}


# ---------------------------------------------------------------- study

def test_study_from_a_dict(tmp_path):
    cfg = {
        "input": {"phantom_shape": "40x96x96", "phantom_grains": 10, "phantom_seed": 3},
        "select": {"d_min_mm": 0.0, "d_max_mm": 10.0, "max_grains": 2, "drop_border": False},
        "crush": {"n_blocks": 20},
    }
    stages = []
    r = gb.study(cfg, tmp_path / "s", progress=lambda s, x: stages.append(s))
    assert r["n_crushed"] == 2 and r["n_failed"] == 0
    assert (tmp_path / "s" / "manifest.json").exists()
    assert "crush" in stages and "measure" in stages
    with pytest.raises(gb.InvalidParameter, match="unknown field"):
        gb.study({"selekt": {}}, tmp_path / "t")
    # A failed stage keeps the crate's error as its cause: a missing scan is bad input.
    with pytest.raises(gb.InvalidInput, match="does not exist"):
        gb.study({"input": {"volume": str(tmp_path / "missing.tif")}}, tmp_path / "u")


# ---------------------------------------------------------------- bad input

def test_bad_inputs_raise_the_right_exceptions(tmp_path, ph, grain):
    g, sp = ph["grey"], ph["spacing_m"]
    with pytest.raises(gb.InvalidParameter, match="median_sise"):
        gb.segment(g, sp, median_sise=3)
    with pytest.raises(gb.InvalidParameter, match="markers"):
        gb.segment(g, sp, markers="nonsense")
    with pytest.raises(gb.InvalidParameter, match="spacing_m argument"):
        gb.segment(g, sp, voxel_size="20um")
    with pytest.raises(TypeError, match="float64"):
        gb.segment(g.astype(np.float64), sp)
    with pytest.raises(TypeError, match="numpy"):
        gb.segment([[1, 2], [3, 4]], sp)
    with pytest.raises(ValueError, match="3D"):
        gb.segment(g.reshape(-1), sp)
    with pytest.raises(ValueError, match="metres"):
        gb.segment(g, 20.0)
    with pytest.raises(ValueError, match="metres"):
        gb.segment(g, float("nan"))
    with pytest.raises(gb.InvalidInput):
        gb.measure(np.zeros((4, 4, 4), np.uint32), 1e-5)
    with pytest.raises(ValueError, match="non-negative"):
        gb.measure(-np.ones((4, 4, 4), np.int32), 1e-5)
    with pytest.raises(gb.InvalidInput):
        gb.read_volume(tmp_path / "missing.tif")
    trunc = tmp_path / "trunc.tif"
    gb.write_volume(trunc, g, sp)
    trunc.write_bytes(trunc.read_bytes()[:2000])
    with pytest.raises(gb.InvalidInput):
        gb.read_volume(trunc)
    v, f = grain
    with pytest.raises(gb.InvalidParameter, match="pb_rmull"):
        gb.crush(v, f, pb_rmull=0.5)
    with pytest.raises(gb.InvalidParameter):
        gb.crush(v, f, blocks=0)
    with pytest.raises(gb.InvalidParameter):
        gb.crush(v, f, section="disc")
    with pytest.raises(ValueError, match="vertex index"):
        gb.crush(v, f + len(v))
    vn = v.copy()
    vn[0, 0] = np.nan
    with pytest.raises(gb.InvalidInput):
        gb.crush(vn, f, blocks=20)
    with pytest.raises(gb.InvalidInput):
        gb.crush(v, f[:-5], blocks=20)  # an open surface
    with pytest.raises(gb.InvalidInput):
        gb.weibull([1.0])
    with pytest.raises(gb.InvalidInput):
        gb.weibull([1.0, float("nan"), 2.0])
    with pytest.raises(gb.InvalidParameter):
        gb.weibull([1.0, 2.0, 3.0], method="median")
    with pytest.raises(gb.InvalidParameter):
        gb.fit([1, 2, 3, 4], [1, 2, 3, 4], "cubic")
    with pytest.raises(gb.GrainbreakError):
        gb.fit([1, 2, 3], [1, 2], "linear")
    assert issubclass(gb.InvalidInput, gb.GrainbreakError)
    assert issubclass(gb.InvalidParameter, gb.GrainbreakError)


def test_help_lists_the_cli_options():
    doc = gb.segment.__doc__
    assert "median_size = 3" in doc and "min_distance = 2" in doc
    assert "merge_saddle" in doc and "merge_over" in doc
    assert "crush" in gb.crush.__doc__ and "blocks" in gb.crush.__doc__
    assert "voxel_size" not in doc  # the spacing is an argument, not an option


# ---------------------------------------------------------------- helpers

def write_binary_stl(path, v, f):
    import struct
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(f)))
        for t in f:
            fh.write(struct.pack("<3f", 0, 0, 0))
            for i in t:
                fh.write(struct.pack("<3f", *v[i]))
            fh.write(b"\0\0")


def mesh_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


MEMORY_PROBE = """
import sys, numpy as np, grainbreak as gb
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) * 1024
a = np.ones((100, 512, 1024), dtype=np.uint32, order=sys.argv[1])  # 210 MB
h0 = hwm()
gb.write_volume(sys.argv[2], a, 1e-5)
print((hwm() - h0) / a.nbytes)
"""


@pytest.mark.parametrize("order", ["C", "F"])
def test_an_array_is_copied_once_on_the_way_in(tmp_path, order):
    if not Path("/proc/self/status").exists():
        pytest.skip("needs /proc (Linux)")
    r = subprocess.run([sys.executable, "-c", MEMORY_PROBE, order, str(tmp_path / "v.tif")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    growth = float(r.stdout)
    # One copy of the array (plus the writer's small buffers); two copies would be >= 2.
    assert 0.9 < growth < 1.3, growth


def test_quickstart_runs(tmp_path):
    pytest.importorskip("matplotlib")
    script = ROOT / "examples" / "python" / "quickstart.py"
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("crush     label") == 3 and "weibull   m" in r.stdout
    png = (tmp_path / "survival.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
