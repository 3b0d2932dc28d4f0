//! Exact Euclidean distance transform with anisotropic voxel spacing.
//!
//! Algorithm: Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions",
//! Theory of Computing 8 (2012). The squared distance is separable: a 1D pass along x gives
//! the squared distance to the nearest background voxel in the same row, and each further
//! pass along y and then z takes the lower envelope of parabolas `w (p - q)^2 + f(q)` with
//! `w` the squared spacing of that axis. Each pass is exact, so the result is the exact
//! Euclidean distance (the same as `scipy.ndimage.distance_transform_edt(mask, sampling)`),
//! in O(N) time, and every line is independent, so the passes run in parallel.

use crate::error::Result;
use crate::grid::{check_shape, check_spacing, for_each_line, relative_spacing, Shape};
use rayon::prelude::*;

/// Distance (in the unit of `spacing`, e.g. metres) from every foreground voxel
/// (`mask[i] == true`) to the centre of the nearest background voxel; 0 on background.
///
/// As in scipy, the outside of the volume is *not* background: a grain cut by the volume
/// border keeps growing distances towards the border. When the mask has no background voxel
/// at all, every value is `f32::INFINITY`. Storage is f32 (4 bytes/voxel, the only allocation
/// besides small per-thread line buffers); internally the squared distances are computed in
/// units of the smallest spacing, which keeps them exact integers for isotropic voxels up to
/// 4096 voxels of distance.
pub fn distance_transform_edt(mask: &[bool], shape: Shape, spacing: [f64; 3]) -> Result<Vec<f32>> {
    check_shape(mask.len(), shape)?;
    check_spacing(spacing)?;
    let (rel, smin) = relative_spacing(spacing);
    let mut d2: Vec<f32> = mask
        .par_iter()
        .map(|&m| if m { f32::INFINITY } else { 0.0 })
        .collect();
    squared_edt_in_place(&mut d2, shape, rel);
    let scale = smin as f32;
    d2.par_iter_mut().for_each(|v| *v = v.sqrt() * scale);
    Ok(d2)
}

/// Squared EDT in place: `f` holds 0 on background and +inf on foreground on entry, the
/// squared distance (in units where the spacing is `rel`) on exit.
pub(crate) fn squared_edt_in_place(f: &mut [f32], shape: Shape, rel: [f64; 3]) {
    // Pass along x: nearest background in the row by two sweeps (cheaper than the envelope
    // when the input is binary).
    let wx = rel[2] * rel[2];
    for_each_line(f, shape, 2, |inp, out| {
        let n = inp.len();
        let mut last: Option<usize> = None;
        for i in 0..n {
            if inp[i] == 0.0 {
                last = Some(i);
            }
            out[i] = match last {
                Some(l) => (i - l) as f32,
                None => f32::INFINITY,
            };
        }
        let mut next: Option<usize> = None;
        for i in (0..n).rev() {
            if inp[i] == 0.0 {
                next = Some(i);
            }
            if let Some(nn) = next {
                out[i] = out[i].min((nn - i) as f32);
            }
            if out[i].is_finite() {
                out[i] = ((out[i] as f64).powi(2) * wx) as f32;
            }
        }
    });
    // With unit weights every finite value is an integer (squared distances in voxels), and
    // below 2^24 an f32 holds it exactly: the envelope can then be built in integer
    // arithmetic, which gives the same values without a division per parabola.
    let longest = shape.iter().copied().max().unwrap_or(0) as f64;
    let isotropic_exact = rel.iter().all(|&r| r == 1.0) && 3.0 * longest * longest < 16_777_216.0;
    for axis in [1usize, 0] {
        if shape[axis] == 1 {
            continue;
        }
        let w = rel[axis] * rel[axis];
        if w == 1.0 && isotropic_exact {
            for_each_line(f, shape, axis, lower_envelope_unit);
        } else {
            for_each_line(f, shape, axis, |inp, out| lower_envelope(inp, w, out));
        }
    }
}

/// One Felzenszwalb–Huttenlocher pass: `out[p] = min_q w (p - q)^2 + f[q]`, skipping
/// infinite samples (lines with no finite sample stay infinite). Arithmetic in f64 so the
/// breakpoints are not perturbed by f32 rounding.
pub(crate) fn lower_envelope(f: &[f32], w: f64, out: &mut [f32]) {
    let n = f.len();
    let mut v: Vec<usize> = Vec::with_capacity(n);
    let mut z: Vec<f64> = Vec::with_capacity(n + 1);
    for q in 0..n {
        let fq = f[q] as f64;
        if !fq.is_finite() {
            continue;
        }
        let mut s = f64::NEG_INFINITY;
        while let Some(&p) = v.last() {
            let fp = f[p] as f64;
            let qf = q as f64;
            let pf = p as f64;
            s = ((fq + w * qf * qf) - (fp + w * pf * pf)) / (2.0 * w * (qf - pf));
            if s <= *z.last().unwrap() {
                v.pop();
                z.pop();
                s = f64::NEG_INFINITY;
            } else {
                break;
            }
        }
        v.push(q);
        z.push(if v.len() == 1 { f64::NEG_INFINITY } else { s });
    }
    if v.is_empty() {
        out.iter_mut().for_each(|o| *o = f32::INFINITY);
        return;
    }
    let mut k = 0usize;
    for p in 0..n {
        let pf = p as f64;
        while k + 1 < v.len() && z[k + 1] < pf {
            k += 1;
        }
        let q = v[k] as f64;
        out[p] = (w * (pf - q) * (pf - q) + f[v[k]] as f64) as f32;
    }
}

/// [`lower_envelope`] for `w = 1` on integer-valued samples (each finite `f[q]` an integer
/// below 2^24): the parabola intersections are kept as fractions `num / den` and compared by
/// cross-multiplication in i64, so no division is done and the result is the same exact
/// integer minimum. Infinite samples are skipped as there.
pub(crate) fn lower_envelope_unit(f: &[f32], out: &mut [f32]) {
    let n = f.len();
    // (vertex q, f(q) + q^2, intersection with the previous parabola as num / den; den > 0).
    let mut v: Vec<(i64, i64, i64, i64)> = Vec::with_capacity(n);
    for (q, &fq) in f.iter().enumerate() {
        if !fq.is_finite() {
            continue;
        }
        let q = q as i64;
        let hq = fq as i64 + q * q;
        let (mut num, mut den) = (0i64, 0i64);
        while let Some(&(p, hp, zn, zd)) = v.last() {
            // s = (hq - hp) / (2 (q - p)); pop while s <= z(last) (z = -inf for the first).
            num = hq - hp;
            den = 2 * (q - p);
            if zd != 0 && num * zd <= zn * den {
                v.pop();
            } else {
                break;
            }
        }
        if v.is_empty() {
            den = 0; // -inf
        }
        v.push((q, hq, num, den));
    }
    if v.is_empty() {
        out.iter_mut().for_each(|o| *o = f32::INFINITY);
        return;
    }
    let mut k = 0usize;
    for (p, o) in out.iter_mut().enumerate() {
        let p = p as i64;
        // Advance while the next parabola starts before p: num / den < p.
        while k + 1 < v.len() && v[k + 1].2 < p * v[k + 1].3 {
            k += 1;
        }
        let (q, hq, _, _) = v[k];
        *o = (hq - q * q + (p - q) * (p - q)) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn brute(mask: &[bool], shape: Shape, sp: [f64; 3]) -> Vec<f64> {
        let [nz, ny, nx] = shape;
        let bg: Vec<(usize, usize, usize)> = (0..nz * ny * nx)
            .filter(|&i| !mask[i])
            .map(|i| crate::grid::unravel(i, shape))
            .collect();
        (0..nz * ny * nx)
            .map(|i| {
                if !mask[i] {
                    return 0.0;
                }
                let (z, y, x) = crate::grid::unravel(i, shape);
                bg.iter()
                    .map(|&(a, b, c)| {
                        let dz = (z as f64 - a as f64) * sp[0];
                        let dy = (y as f64 - b as f64) * sp[1];
                        let dx = (x as f64 - c as f64) * sp[2];
                        (dz * dz + dy * dy + dx * dx).sqrt()
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    #[test]
    fn matches_brute_force_on_random_volumes() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for trial in 0..40 {
            let shape = [
                rng.random_range(1..9),
                rng.random_range(1..10),
                rng.random_range(1..11),
            ];
            let sp = if trial % 2 == 0 {
                [1.0, 1.0, 1.0]
            } else {
                [
                    rng.random_range(0.3..3.0),
                    rng.random_range(0.3..3.0),
                    rng.random_range(0.3..3.0),
                ]
            };
            let p_fg = rng.random_range(0.5..0.97);
            let n = shape.iter().product::<usize>();
            let mut mask: Vec<bool> = (0..n).map(|_| rng.random_bool(p_fg)).collect();
            mask[rng.random_range(0..n)] = false; // at least one background voxel
            let got = distance_transform_edt(&mask, shape, sp).unwrap();
            let want = brute(&mask, shape, sp);
            for i in 0..n {
                let tol = 1e-5 * want[i].max(1.0);
                assert!(
                    (got[i] as f64 - want[i]).abs() < tol,
                    "trial {trial} shape {shape:?} sp {sp:?} voxel {i}: {} vs {}",
                    got[i],
                    want[i]
                );
            }
        }
    }

    #[test]
    fn integer_envelope_equals_the_float_one() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..2000 {
            let n = rng.random_range(1..60);
            let f: Vec<f32> = (0..n)
                .map(|_| {
                    if rng.random_bool(0.3) {
                        f32::INFINITY
                    } else {
                        rng.random_range(0..3000u32) as f32
                    }
                })
                .collect();
            let (mut a, mut b) = (vec![0f32; n], vec![0f32; n]);
            lower_envelope(&f, 1.0, &mut a);
            lower_envelope_unit(&f, &mut b);
            assert_eq!(a, b, "{f:?}");
        }
    }

    #[test]
    fn single_background_voxel_gives_exact_radii() {
        let shape = [9, 9, 9];
        let mut mask = vec![true; 729];
        mask[4 * 81 + 4 * 9 + 4] = false;
        let sp = [2e-6, 1e-6, 1e-6];
        let d = distance_transform_edt(&mask, shape, sp).unwrap();
        // voxel (0, 0, 0): offsets (4, 4, 4) -> sqrt((8e-6)^2 + (4e-6)^2 + (4e-6)^2)
        let want = (64.0f64 + 16.0 + 16.0).sqrt() * 1e-6;
        assert!((d[0] as f64 - want).abs() < 1e-12, "{} vs {want}", d[0]);
    }

    #[test]
    fn all_foreground_is_infinite() {
        let d = distance_transform_edt(&[true; 8], [2, 2, 2], [1.0; 3]).unwrap();
        assert!(d.iter().all(|v| v.is_infinite()));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(distance_transform_edt(&[true; 7], [2, 2, 2], [1.0; 3]).is_err());
        assert!(distance_transform_edt(&[true; 8], [2, 2, 2], [1.0, 0.0, 1.0]).is_err());
        assert!(distance_transform_edt(&[], [0, 2, 2], [1.0; 3]).is_err());
    }
}
