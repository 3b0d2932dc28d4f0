"""gen2: a second synthetic micro-CT sand generator, independent of `grainbreak phantom`.

It shares no code and no shape model with the Rust phantom (random polytopes separated by
shared planes). Two shape models:

* ``voronoi`` (default): seeds are placed by polydisperse random sequential addition (RSA) of
  spheres, largest first, in the box extended by a margin (so grains at the faces are cut, as in
  a CT crop). The seeds define a Laguerre (power) tessellation with weights r_i^2, which fills
  space with cells whose sizes follow the sphere radii. Each grain is its cell shrunk toward its
  seed by a factor s (every face plane moved from distance h_ij to s*h_ij) and intersected
  with a rounding ball of radius rho_i = s * R_cell,i * (0.9 + 0.9 * angularity). Small shrink
  (dense packing, s ~ 0.96) gives faceted grains whose neighbours face them across gaps of well
  under a voxel: large flat contacts. Large shrink (sparse, s ~ 0.7) gives separated grains.
  angularity 0 gives balls with flat cuts; 1 gives nearly pure polyhedra.
* ``superellipsoid``: grains are superellipsoids |u/a|^p + |v/b|^p + |w/c|^p <= 1 with random
  orientation (uniform random rotation), aspect ratio drawn in [1 + 0.6 (A - 1), A] (A = --aspect),
  exponent p = 2 + 6 * angularity (2 = ellipsoid, 8 = box-like). Centres are placed by RSA of
  each grain's chain of 5 spheres along its long axis; then every grain is inflated by
  --inflate and overlaps are clipped: a voxel belongs to the grain with the smallest normalised
  gauge F_i(x) (an anisotropic, multiplicatively weighted Voronoi split), so overlapping grains
  meet on contact surfaces.

Both: each grain keeps only its largest 6-connected piece, labels are renumbered 1..n.

Rendering: the label field is evaluated at voxel centres of a grid refined --supersample times
per axis (partial volume: 2 = each output voxel averages 2x2x2 sub-voxels; truth = solid where
>= half its sub-voxels are solid, label = most frequent grain among them). Grey = pore +
contrast * solid fraction, then Gaussian blur (sigma in output voxels), ring artefacts
(concentric rings around a z-parallel axis near the slice centre, same in every slice), a
linear grey-level drift across the volume (a ramp of +-drift * contrast along a random
direction), Gaussian noise (SD = noise * contrast); written as uint16 grey.tif and uint32
labels.tif (0 = pore) with tifffile, and params.json with every parameter and the measured grain
statistics. Deterministic for a seed (numpy default_rng).

    python gen2.py --out DIR --shape 64x192x192 --size 16 --packing dense --seed 1
"""
import argparse
import json
import math
import os
import time

import numpy as np
import tifffile
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

PORE_GREY = 8000.0
GRAIN_GREY = 28000.0
CONTRAST = GRAIN_GREY - PORE_GREY


def parse_shape(s):
    v = [int(t) for t in s.lower().split("x")]
    if len(v) != 3:
        raise SystemExit(f"--shape {s}: give ZxYxX")
    return tuple(v)


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def draw_sizes(rng, mean, spread, n):
    """Volume-equivalent diameters: lognormal with the given mean and log-SD `spread`."""
    if spread <= 0:
        return np.full(n, float(mean))
    mu = math.log(mean) - 0.5 * spread * spread
    d = rng.lognormal(mu, spread, size=n)
    return np.clip(d, 0.35 * mean, 3.5 * mean)


def ball_offsets(r):
    """Integer offsets of the voxels within radius r of the origin."""
    k = int(math.ceil(r))
    g = np.arange(-k, k + 1)
    zz, yy, xx = np.meshgrid(g, g, g, indexing="ij")
    m = zz * zz + yy * yy + xx * xx <= r * r
    return np.stack([zz[m], yy[m], xx[m]], axis=1)


def rsa(rng, lo, hi, chains, attempts, batch=32):
    """Random sequential addition on a unit occupancy grid of the extended box: each object
    (a chain of spheres, offsets (k,3) from its centre and radii (k,)) is tried at random
    positions, `batch` at a time, and placed at the first one whose core voxels are all free.
    Returns positions (NaN for objects that found no free place in `attempts` tries)."""
    dims = np.ceil(hi - lo).astype(int) + 3
    occ = np.zeros(dims, dtype=bool)
    flat = occ.ravel()
    strides = np.array([dims[1] * dims[2], dims[2], 1])
    pos = np.full((len(chains), 3), np.nan)
    for i, (off, rad) in enumerate(chains):
        pts = np.unique(np.concatenate([np.rint(o).astype(int) + ball_offsets(r) for o, r in zip(off, rad)]), axis=0)
        ext = np.abs(pts).max(axis=0)
        pidx = pts @ strides
        for _ in range(max(1, attempts // batch)):
            c = rng.uniform(lo, hi, size=(batch, 3))
            ci = np.rint(c - lo).astype(int) + 1
            ci = np.clip(ci, ext, dims - 1 - ext)  # cores kept inside the grid
            base = ci @ strides
            hit = flat[base[:, None] + pidx[None, :]].any(axis=1)
            free = np.nonzero(~hit)[0]
            if len(free):
                k = free[0]
                flat[base[k] + pidx] = True
                pos[i] = ci[k] - 1 + lo
                break
    return pos


def fine_coords(n, f):
    """Positions (output voxel units) of the sub-voxel centres along one axis."""
    return ((np.arange(n * f) + 0.5) / f - 0.5).astype(np.float32)


def render_voronoi(a, rng, shape, f):
    Z, Y, X = shape
    dens = a.packing == "dense"
    s_mean = a.shrink if a.shrink is not None else (0.80 if dens else 0.70)
    p_contact = a.contact if a.contact is not None else (0.6 if dens else 0.0)
    round_k = 0.9 + 0.9 * a.angularity
    # Target grain diameters d_i; cells d_i / s. The ball clip removes some volume, ignored here.
    margin = 0.75 * a.size * (1 + a.spread)
    lo = np.array([-margin] * 3)
    hi = np.array([Z - 1 + margin, Y - 1 + margin, X - 1 + margin])
    v_ext = float(np.prod(hi - lo))
    v_box = float(Z * Y * X)
    size = a.size
    if a.grains:
        # the number of cells whose seed lies in the box is set; the size follows from it
        size = s_mean * (6 * v_box / (math.pi * a.grains)) ** (1 / 3)
    d = []
    vol = 0.0
    while vol < v_ext:
        di = float(draw_sizes(rng, size, a.spread, 1)[0])
        d.append(di)
        vol += math.pi / 6 * (di / s_mean) ** 3
    d = np.sort(np.array(d))[::-1]
    r_cell = d / s_mean / 2
    beta = 0.62  # RSA sphere radius / cell radius: RSA packing fraction 0.24
    chains = [(np.zeros((1, 3)), np.array([beta * rc])) for rc in r_cell]
    pos = rsa(rng, lo, hi, chains, a.attempts)
    ok = ~np.isnan(pos[:, 0])
    n_skipped = int((~ok).sum())
    c = pos[ok]
    r_cell = r_cell[ok]
    w = (beta * r_cell) ** 2
    s = np.clip(s_mean + a.shrink_sd * rng.standard_normal(len(c)), 0.3, 1.0)
    rho = s * r_cell * round_k
    tree = cKDTree(c)
    rmax = float(np.sqrt(w.max()))
    fz, fy, fx = fine_coords(Z, f), fine_coords(Y, f), fine_coords(X, f)
    lab = np.zeros((Z * f, Y * f, X * f), dtype=np.uint32)
    for i in range(len(c)):
        ci = c[i]
        lo_i = np.maximum(np.floor((ci - rho[i] + 0.5) * f - 0.5).astype(int), 0)
        hi_i = np.minimum(np.ceil((ci + rho[i] + 0.5) * f - 0.5).astype(int) + 1, lab.shape)
        if np.any(hi_i <= lo_i):
            continue
        dz = fz[lo_i[0]:hi_i[0]] - np.float32(ci[0])
        dy = fy[lo_i[1]:hi_i[1]] - np.float32(ci[1])
        dx = fx[lo_i[2]:hi_i[2]] - np.float32(ci[2])
        ball = (dz[:, None, None] ** 2 + dy[None, :, None] ** 2 + dx[None, None, :] ** 2) <= rho[i] ** 2
        iz, iy, ix = np.nonzero(ball)
        if len(iz) == 0:
            continue
        # power-diagram neighbours whose (shrunk) face plane can cut the ball
        q = rho[i] / s[i]
        cand = tree.query_ball_point(ci, q + math.sqrt(q * q + rmax * rmax) + 1e-6)
        cand = np.array([j for j in cand if j != i], dtype=int)
        keep = np.ones(len(iz), dtype=bool)
        if len(cand):
            dv = c[cand] - ci
            D = np.linalg.norm(dv, axis=1)
            h = (D * D + w[i] - w[cand]) / (2 * D)
            sel = h < rho[i] / s[i]  # (contact faces at h >= s h: also tested, h < rho / s)
            if np.any(sel):
                n = (dv[sel] / D[sel, None]).astype(np.float32)
                # faces of contact pairs stay on the shared bisector (the two grains meet
                # there), the others move in to s_i * h_ij (a gap)
                js = cand[sel]
                lo_ij = np.minimum(js, i).astype(np.uint64)
                hi_ij = np.maximum(js, i).astype(np.uint64)
                u = ((lo_ij * np.uint64(73856093)) ^ (hi_ij * np.uint64(19349663)) ^ np.uint64(a.seed * 83492791 % 2**31)) % np.uint64(1000003)
                contact = u.astype(np.float64) / 1000003.0 < p_contact
                thr = np.where(contact, h[sel], s[i] * h[sel]).astype(np.float32)
                P = np.stack([dz[iz], dy[iy], dx[ix]], axis=1)
                keep = np.all(P @ n.T <= thr, axis=1)
        sub = lab[lo_i[0]:hi_i[0], lo_i[1]:hi_i[1], lo_i[2]:hi_i[2]]
        sub[iz[keep], iy[keep], ix[keep]] = i + 1
    info = {"n_seeds_placed": int(len(c)), "n_seeds_skipped": n_skipped, "shrink_mean": s_mean, "p_contact": p_contact,
            "target_size": size, "rsa_beta": beta, "margin": margin}
    return lab, info


def render_superellipsoid(a, rng, shape, f):
    Z, Y, X = shape
    dens = a.packing == "dense"
    kappa = a.inflate if a.inflate is not None else (1.0 if dens else 0.80)
    gamma = 0.8  # RSA chain sphere radius / minor semi-axis
    p_exp = 2.0 + 6.0 * a.angularity
    margin = 0.75 * a.size * max(1.0, a.aspect ** (2 / 3)) * (1 + a.spread)
    lo = np.array([-margin] * 3)
    hi = np.array([Z - 1 + margin, Y - 1 + margin, X - 1 + margin])
    v_ext = float(np.prod(hi - lo))
    phi = 0.55 if dens else 0.30
    size = a.size
    if a.grains:
        size = (6 * phi * Z * Y * X / (math.pi * a.grains)) ** (1 / 3)
    d = []
    vol = 0.0
    while vol < phi * v_ext:
        di = float(draw_sizes(rng, size, a.spread, 1)[0])
        d.append(di)
        vol += math.pi / 6 * di ** 3
    d = np.sort(np.array(d))[::-1]
    n = len(d)
    ar = rng.uniform(1 + 0.6 * (a.aspect - 1), a.aspect, size=n) if a.aspect > 1 else np.ones(n)
    t = rng.uniform(0.85, 1.15, size=n)
    axes = np.stack([ar ** (2 / 3), ar ** (-1 / 3) * t, ar ** (-1 / 3) / t], axis=1) * (d / 2)[:, None]
    rots = [random_rotation(rng) for _ in range(n)]
    chains = []
    for i in range(n):
        b = axes[i, 1:].min()
        L = max(axes[i, 0] - b, 0.0)
        off = np.outer(np.linspace(-1, 1, 5) * L, rots[i][:, 0])
        chains.append((off, np.full(5, gamma * b)))
    pos = rsa(rng, lo, hi, chains, a.attempts)
    ok = ~np.isnan(pos[:, 0])
    n_skipped = int((~ok).sum())
    fz, fy, fx = fine_coords(Z, f), fine_coords(Y, f), fine_coords(X, f)
    fshape = (Z * f, Y * f, X * f)
    lab = np.zeros(fshape, dtype=np.uint32)
    fmin = np.full(fshape, np.inf, dtype=np.float32)
    k = 0
    for i in np.nonzero(ok)[0]:
        k += 1
        ci = pos[i]
        R = kappa * axes[i].max()
        lo_i = np.maximum(np.floor((ci - R + 0.5) * f - 0.5).astype(int), 0)
        hi_i = np.minimum(np.ceil((ci + R + 0.5) * f - 0.5).astype(int) + 1, fshape)
        if np.any(hi_i <= lo_i):
            continue
        dz = fz[lo_i[0]:hi_i[0]] - np.float32(ci[0])
        dy = fy[lo_i[1]:hi_i[1]] - np.float32(ci[1])
        dx = fx[lo_i[2]:hi_i[2]] - np.float32(ci[2])
        rot = rots[i].astype(np.float32)
        g = np.zeros((len(dz), len(dy), len(dx)), dtype=np.float32)
        for ax in range(3):
            u = dz[:, None, None] * rot[0, ax] + dy[None, :, None] * rot[1, ax] + dx[None, None, :] * rot[2, ax]
            g += np.abs(u / np.float32(kappa * axes[i, ax])) ** np.float32(p_exp)
        g **= np.float32(1 / p_exp)
        sl = (slice(lo_i[0], hi_i[0]), slice(lo_i[1], hi_i[1]), slice(lo_i[2], hi_i[2]))
        fm = fmin[sl]
        upd = g < fm
        fm[upd] = g[upd]
        lab[sl][upd] = k
    lab[fmin > 1] = 0
    info = {"n_seeds_placed": int(ok.sum()), "n_seeds_skipped": n_skipped, "inflate": kappa,
            "exponent_p": p_exp, "target_size": size, "target_phi": phi, "margin": margin,
            "aspect_mean": float(ar[ok].mean())}
    return lab, info


def keep_largest_pieces(lab):
    """Each label keeps its largest 6-connected piece; the rest becomes pore. Renumber 1..n."""
    objs = ndi.find_objects(lab)
    for i, sl in enumerate(objs):
        if sl is None:
            continue
        sub = lab[sl]
        m = sub == i + 1
        cc, n = ndi.label(m)
        if n > 1:
            sizes = np.bincount(cc.ravel())
            sizes[0] = 0
            sub[m & (cc != sizes.argmax())] = 0
    ids = np.unique(lab)
    ids = ids[ids > 0]
    lut = np.zeros(int(lab.max()) + 1, dtype=np.uint32)
    lut[ids] = np.arange(1, len(ids) + 1, dtype=np.uint32)
    return lut[lab]


def downsample(lab, f):
    """Partial volume: solid fraction per output voxel and the majority truth label."""
    if f == 1:
        return (lab > 0).astype(np.float32), lab
    Z, Y, X = (s // f for s in lab.shape)
    blocks = lab.reshape(Z, f, Y, f, X, f).transpose(0, 2, 4, 1, 3, 5).reshape(Z, Y, X, f ** 3)
    frac = (blocks > 0).mean(axis=3, dtype=np.float32)
    srt = np.sort(blocks, axis=3)
    # most frequent non-zero value in each sorted block
    best = np.zeros((Z, Y, X), dtype=np.uint32)
    best_n = np.zeros((Z, Y, X), dtype=np.int32)
    run = np.ones((Z, Y, X), dtype=np.int32)
    for k in range(f ** 3):
        if k > 0:
            same = srt[..., k] == srt[..., k - 1]
            run = np.where(same, run + 1, 1)
        better = (srt[..., k] > 0) & (run > best_n)
        best = np.where(better, srt[..., k], best)
        best_n = np.where(better, run, best_n)
    truth = np.where(frac >= 0.5, best, 0).astype(np.uint32)
    return frac, truth


def add_rings(grey, rng, amp):
    Z, Y, X = grey.shape
    cy = (Y - 1) / 2 + rng.uniform(-0.05, 0.05) * Y
    cx = (X - 1) / 2 + rng.uniform(-0.05, 0.05) * X
    yy, xx = np.mgrid[0:Y, 0:X]
    r = np.hypot(yy - cy, xx - cx)
    rmax = r.max()
    n_rings = int(8 + rmax / 8)
    ring = np.zeros((Y, X), dtype=np.float32)
    for _ in range(n_rings):
        r0 = rng.uniform(1.0, rmax)
        width = rng.uniform(0.5, 1.3)
        a = amp * CONTRAST * rng.uniform(0.5, 1.0) * rng.choice([-1.0, 1.0])
        ring += (a * np.exp(-0.5 * ((r - r0) / width) ** 2)).astype(np.float32)
    grey += ring[None]
    return {"ring_centre_yx": [cy, cx], "n_rings": n_rings}


def add_drift(grey, rng, amp):
    Z, Y, X = grey.shape
    v = rng.normal(size=3)
    v /= np.linalg.norm(v)
    zz = (np.arange(Z) - (Z - 1) / 2) * v[0]
    yy = (np.arange(Y) - (Y - 1) / 2) * v[1]
    xx = (np.arange(X) - (X - 1) / 2) * v[2]
    extent = abs(zz).max() + abs(yy).max() + abs(xx).max()
    ramp = (zz[:, None, None] + yy[None, :, None] + xx[None, None, :]) / max(extent, 1e-9)
    grey += (amp * CONTRAST * ramp).astype(np.float32)
    return {"drift_direction_zyx": v.tolist()}


def grain_stats(truth):
    n = int(truth.max())
    vols = np.bincount(truth.ravel(), minlength=n + 1)[1:]
    present = vols > 0
    border = np.zeros(n + 1, dtype=bool)
    for ax in range(3):
        for idx in (0, -1):
            border[np.unique(np.take(truth, idx, axis=ax))] = True
    border = border[1:]
    touch = np.zeros(n + 1, dtype=bool)
    contact_faces = 0
    for ax in range(3):
        a0 = np.take(truth, np.arange(truth.shape[ax] - 1), axis=ax)
        a1 = np.take(truth, np.arange(1, truth.shape[ax]), axis=ax)
        m = (a0 > 0) & (a1 > 0) & (a0 != a1)
        touch[a0[m]] = True
        touch[a1[m]] = True
        contact_faces += int(m.sum())
    touch = touch[1:]
    d = (6 * vols[present] / math.pi) ** (1 / 3)
    inner = present & ~border
    di = (6 * vols[inner] / math.pi) ** (1 / 3)
    return {
        "n_grains": int(present.sum()),
        "n_touching_border": int((present & border).sum()),
        "fraction_touching": float(touch[present].mean()) if present.any() else 0.0,
        "contact_voxel_faces": contact_faces,
        "solid_fraction": float((truth > 0).mean()),
        "d_eq_vox_mean_all": float(d.mean()) if len(d) else 0.0,
        "d_eq_vox_mean_interior": float(di.mean()) if len(di) else 0.0,
        "d_eq_vox_p5_p95_interior": [float(np.percentile(di, 5)), float(np.percentile(di, 95))] if len(di) else None,
    }


def generate(a):
    t0 = time.perf_counter()
    rng = np.random.default_rng(a.seed)
    shape = parse_shape(a.shape)
    f = a.supersample
    if a.model == "voronoi":
        lab, info = render_voronoi(a, rng, shape, f)
    else:
        lab, info = render_superellipsoid(a, rng, shape, f)
    lab = keep_largest_pieces(lab)
    frac, truth = downsample(lab, f)
    del lab
    truth = keep_largest_pieces(truth)  # majority voting can isolate a voxel
    grey = (PORE_GREY + CONTRAST * frac).astype(np.float32)
    del frac
    if a.blur > 0:
        grey = ndi.gaussian_filter(grey, a.blur)
    rng_art = np.random.default_rng([a.seed, 7])
    if a.rings > 0:
        info.update(add_rings(grey, rng_art, a.rings))
    if a.drift > 0:
        info.update(add_drift(grey, rng_art, a.drift))
    if a.noise > 0:
        grey += (a.noise * CONTRAST * rng_art.standard_normal(grey.shape, dtype=np.float32))
    grey = np.clip(np.rint(grey), 0, 65535).astype(np.uint16)
    stats = grain_stats(truth)
    return grey, truth, info, stats, time.perf_counter() - t0


def build_parser():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory (grey.tif, labels.tif, params.json)")
    ap.add_argument("--shape", default="64x192x192", help="ZxYxX voxels")
    ap.add_argument("--model", choices=["voronoi", "superellipsoid"], default="voronoi")
    ap.add_argument("--grains", type=int, default=0, help="number of grains with seed in the box (0: from --size)")
    ap.add_argument("--size", type=float, default=16.0, help="mean volume-equivalent grain diameter, voxels")
    ap.add_argument("--spread", type=float, default=0.15, help="log-SD of the grain diameters")
    ap.add_argument("--aspect", type=float, default=1.0, help="superellipsoid: maximum aspect ratio (long / short)")
    ap.add_argument("--angularity", type=float, default=0.5, help="0 rounded .. 1 faceted")
    ap.add_argument("--packing", choices=["dense", "sparse"], default="dense")
    ap.add_argument("--shrink", type=float, default=None, help="voronoi: cell shrink factor (default 0.80 dense, 0.70 sparse)")
    ap.add_argument("--contact", type=float, default=None, help="voronoi: probability that two neighbouring grains touch along their whole shared face (default 0.6 dense, 0 sparse)")
    ap.add_argument("--shrink-sd", type=float, default=0.01, help="voronoi: SD of the per-grain shrink factor")
    ap.add_argument("--inflate", type=float, default=None, help="superellipsoid: inflation before clipping (default 1.0 dense, 0.80 sparse)")
    ap.add_argument("--attempts", type=int, default=400, help="RSA attempts per grain")
    ap.add_argument("--blur", type=float, default=1.0, help="Gaussian PSF sigma, output voxels")
    ap.add_argument("--noise", type=float, default=0.08, help="noise SD as a fraction of the grain-pore contrast")
    ap.add_argument("--rings", type=float, default=0.0, help="ring-artefact amplitude, fraction of the contrast")
    ap.add_argument("--drift", type=float, default=0.0, help="grey-level ramp amplitude (+-), fraction of the contrast")
    ap.add_argument("--supersample", type=int, default=1, help="partial volume: render at this factor and average (1 = off)")
    ap.add_argument("--seed", type=int, default=1)
    return ap


def main(argv=None):
    a = build_parser().parse_args(argv)
    grey, truth, info, stats, secs = generate(a)
    os.makedirs(a.out, exist_ok=True)
    tifffile.imwrite(os.path.join(a.out, "grey.tif"), grey)
    tifffile.imwrite(os.path.join(a.out, "labels.tif"), truth)
    j = {"generator": "bench/segment/gen2.py", "params": vars(a), "pore_grey": PORE_GREY, "grain_grey": GRAIN_GREY,
         "model_info": info, **stats, "seconds": secs}
    with open(os.path.join(a.out, "params.json"), "w") as fh:
        json.dump(j, fh, indent=1)
    print(json.dumps({k: j[k] for k in ("n_grains", "solid_fraction", "fraction_touching", "d_eq_vox_mean_interior", "seconds")}))
    return j


if __name__ == "__main__":
    main()
