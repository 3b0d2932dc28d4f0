//! The separable filters behind the feature bank: Gaussian kernels and their derivatives,
//! 1D correlation along an axis with reflected borders, box minimum / maximum, and the
//! eigenvalues of the Hessian and structure tensor.

use super::radius;
use crate::grid::{for_each_line, reflect, Shape};
use rayon::prelude::*;

/// The three 1D kernels (smoothing, first and second derivative) of a Gaussian of `sigma`
/// voxels, as correlation weights for offsets -r..=r. Normalised on the grid: sum k0 = 1;
/// sum k1 = 0 and sum t k1(t) = 1 (exact slope of a ramp); sum k2 = 0 and
/// sum t^2 k2(t) / 2 = 1 (exact curvature of a quadratic).
pub fn gaussian_kernels(sigma: f64) -> [Vec<f64>; 3] {
    let r = radius(sigma) as isize;
    let g: Vec<f64> = (-r..=r)
        .map(|t| (-0.5 * (t as f64 / sigma).powi(2)).exp())
        .collect();
    let sg: f64 = g.iter().sum();
    let k0: Vec<f64> = g.iter().map(|v| v / sg).collect();
    if r == 0 {
        // sigma below 1/8 voxel: a delta; no derivative can be measured on a single tap.
        return [k0, vec![0.0], vec![0.0]];
    }
    let t = |i: usize| i as f64 - r as f64;
    let m1: f64 = g.iter().enumerate().map(|(i, v)| t(i) * t(i) * v).sum();
    let k1: Vec<f64> = g.iter().enumerate().map(|(i, v)| t(i) * v / m1).collect();
    let c = m1 / sg;
    let raw2: Vec<f64> = g
        .iter()
        .enumerate()
        .map(|(i, v)| (t(i) * t(i) - c) * v)
        .collect();
    let m2: f64 = raw2
        .iter()
        .enumerate()
        .map(|(i, v)| t(i) * t(i) * v)
        .sum::<f64>()
        / 2.0;
    let k2: Vec<f64> = raw2.iter().map(|v| v / m2).collect();
    [k0, k1, k2]
}

/// Correlates every line of `data` along `axis` with `k` (odd length), reflect boundary.
pub(super) fn correlate_axis(data: &mut [f32], shape: Shape, axis: usize, k: &[f64]) {
    let r = k.len() / 2;
    if k.len() == 1 {
        let w = k[0] as f32;
        if w != 1.0 {
            data.par_iter_mut().for_each(|v| *v *= w);
        }
        return;
    }
    if shape[axis] == 1 {
        // A line of one voxel is a constant under reflection: the sum of the kernel.
        let s: f64 = k.iter().sum();
        data.par_iter_mut()
            .for_each(|v| *v = (*v as f64 * s) as f32);
        return;
    }
    // Gaussian kernels are symmetric (smoothing, second derivative) or antisymmetric (first
    // derivative) by construction: fold the two halves so each tap pair costs one multiply.
    let sym = (1..=r).all(|t| k[r + t] == k[r - t]);
    let anti = k[r] == 0.0 && (1..=r).all(|t| k[r + t] == -k[r - t]);
    let half: Vec<f64> = k[r + 1..].to_vec();
    for_each_line(data, shape, axis, |inp, o| {
        let n = inp.len();
        // Pad once with reflected values so the inner loop has no index arithmetic.
        let mut pad = Vec::with_capacity(n + 2 * r);
        for i in 0..n + 2 * r {
            pad.push(inp[reflect(i as isize - r as isize, n)] as f64);
        }
        for (i, out) in o.iter_mut().enumerate() {
            let c = i + r;
            let acc = if sym {
                let mut acc = k[r] * pad[c];
                for (t, w) in half.iter().enumerate() {
                    acc += w * (pad[c + 1 + t] + pad[c - 1 - t]);
                }
                acc
            } else if anti {
                let mut acc = 0.0;
                for (t, w) in half.iter().enumerate() {
                    acc += w * (pad[c + 1 + t] - pad[c - 1 - t]);
                }
                acc
            } else {
                pad[i..i + k.len()].iter().zip(k).map(|(a, b)| a * b).sum()
            };
            *out = acc as f32;
        }
    });
}

/// Min (or max) over a box of half-widths `r` per axis, reflect boundary, separable.
pub(super) fn minmax_box(data: &[f32], shape: Shape, r: [usize; 3], max: bool) -> Vec<f32> {
    let mut out = data.to_vec();
    for axis in [2usize, 1, 0] {
        let ra = r[axis];
        if ra == 0 || shape[axis] == 1 {
            continue;
        }
        for_each_line(&mut out, shape, axis, |inp, o| {
            let n = inp.len();
            for (i, out) in o.iter_mut().enumerate() {
                let mut m = inp[i];
                for d in 1..=ra as isize {
                    let a = inp[reflect(i as isize - d, n)];
                    let b = inp[reflect(i as isize + d, n)];
                    m = if max {
                        m.max(a).max(b)
                    } else {
                        m.min(a).min(b)
                    };
                }
                *out = m;
            }
        });
    }
    out
}

/// Eigenvalues of the symmetric 3x3 matrix [[a, d, e], [d, b, f], [e, f, c]], descending
/// (trigonometric closed form, Smith 1961).
pub fn sym3_eigenvalues(a: f64, b: f64, c: f64, d: f64, e: f64, f: f64) -> [f64; 3] {
    let p1 = d * d + e * e + f * f;
    let q = (a + b + c) / 3.0;
    let scale = a.abs().max(b.abs()).max(c.abs()).max(p1.sqrt());
    if p1 <= 1e-30 * scale * scale || scale == 0.0 {
        let mut v = [a, b, c];
        v.sort_by(|x, y| y.total_cmp(x));
        return v;
    }
    let p2 = (a - q).powi(2) + (b - q).powi(2) + (c - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let (ba, bb, bc) = ((a - q) / p, (b - q) / p, (c - q) / p);
    let (bd, be, bf) = (d / p, e / p, f / p);
    let det = ba * (bb * bc - bf * bf) - bd * (bd * bc - bf * be) + be * (bd * bf - bb * be);
    let rr = (det / 2.0).clamp(-1.0, 1.0);
    let phi = rr.acos() / 3.0;
    let l0 = q + 2.0 * p * phi.cos();
    let l2 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let l1 = 3.0 * q - l0 - l2;
    let mut v = [l0, l1, l2];
    v.sort_by(|x, y| y.total_cmp(x));
    v
}
