"""The README demo in Python: a synthetic scan, segmented and measured, three grains crushed,
a Weibull fit of their strengths and the survival plot.

    pip install crates/python matplotlib
    python examples/python/quickstart.py [OUT_DIR]

Units: arrays carry SI values (m, N, Pa); the printout uses mm, N and MPa and says so.
"""
import sys
from pathlib import Path

import numpy as np

import grainbreak as gb

out = Path(sys.argv[1] if len(sys.argv) > 1 else "quickstart-out")
out.mkdir(parents=True, exist_ok=True)

# 1. A synthetic micro-CT scan of sand with exact ground truth (20 um voxels).
ph = gb.phantom(shape="64x160x160", grains=30, seed=1, voxel_size="20um")
grey, spacing = ph["grey"], ph["spacing_m"]
gb.write_volume(out / "grey.tif", grey, spacing)
print(f"scan      {grey.shape} voxels of {spacing[0] * 1e6:.1f} um, {ph['summary']['n_grains']} grains")

# 2. Segmentation (the default classical 3D watershed) and its score against the truth.
labels, info = gb.segment(grey, spacing, return_summary=True,
                          progress=lambda stage, frac: None)
s = gb.score(labels, ph["labels"])
print(f"segment   {info['n_grains']} grains, ARI {s['ari']:.4f}, SA50 {s['sa50']:.3f}")

# 3. Size and shape of every grain.
table = gb.measure(labels, spacing)
d_mm = table["d_eq_m"] * 1e3
print(f"measure   d_eq {d_mm.min():.3f}-{d_mm.max():.3f} mm, median EI {np.median(table['ei']):.3f}, "
      f"FI {np.median(table['fi']):.3f}, SI {np.median(table['si']):.3f}, F_D {np.nanmedian(table['fd']):.3f}")

# 4. Crush three grains: the largest that do not touch the scan's border first (a cut grain
#    is not the grain that was scanned), then the largest others.
rank = np.lexsort((-table["volume_m3"], table["touches_border"]))
order = rank[:3]
strengths_mpa = []
for i in order:
    label = int(table["label"][i])
    v, f = gb.mesh(labels, label, spacing, smooth=1.0)
    r = gb.crush(v, f, blocks=60, seed=1)
    sm = r.summary
    strengths_mpa.append(sm["sigma_f_pa"] / 1e6)
    print(f"crush     label {label}: d {sm['d_platen_m'] * 1e3:.3f} mm, peak {sm['peak_force_n']:.2f} N, "
          f"sigma_f {sm['sigma_f_pa'] / 1e6:.2f} MPa, {sm['n_fragments']} fragments "
          f"({sm['n_primary_fragments']} primary)")

# 5. Weibull fit of the strengths (three grains: wide intervals) and the survival plot.
w = gb.weibull(strengths_mpa, method="mle", ps="hazen")
print(f"weibull   m {w['m']:.2f} [{w['m_ci'][0]:.2f}, {w['m_ci'][1]:.2f}], "
      f"sigma_0 {w['sigma0']:.2f} MPa [{w['sigma0_ci'][0]:.2f}, {w['sigma0_ci'][1]:.2f}]")

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

x = np.linspace(0, max(strengths_mpa) * 1.5, 200)
fig, ax = plt.subplots(figsize=(5, 3.6))
ax.plot(w["points"]["strength"], w["points"]["ps"], "o", label="crushed grains (Hazen P_s)")
ax.plot(x, np.exp(-(x / w["sigma0"]) ** w["m"]), "-", label=f"Weibull m={w['m']:.2f}")
ax.set_xlabel("sigma_f = F_f / d^2 (MPa)")
ax.set_ylabel("survival probability P_s")
ax.legend()
fig.tight_layout()
fig.savefig(out / "survival.png", dpi=120)
print(f"figure    {out / 'survival.png'}")
