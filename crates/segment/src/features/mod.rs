//! A filter bank on the grey volume for the supervised foreground classifier
//! ([`crate::pixel_classifier`]).
//!
//! Why: when a global threshold cannot follow the convention of a researcher's hand annotation
//! (the blurred rim counted as grain, one-pixel gaps filled, ...), the usual remedy is to learn
//! the voxel class from a stack of local image features, as ilastik's pixel classification
//! (Berg et al. 2019, Nature Methods 16, 1226) and Trainable Weka Segmentation
//! (Arganda-Carreras et al. 2017, Bioinformatics 33, 2424) do. The default bank here is
//! ilastik's: Gaussian smoothing, Gaussian gradient magnitude, Laplacian of Gaussian,
//! difference of Gaussians and Hessian-of-Gaussian eigenvalues at several scales, plus
//! Weka's local minimum and maximum and the raw grey value.
//!
//! Every filter is 3D when the volume is 3D (an axis of length 1 is skipped, so a single
//! slice gets the 2D filters). Scales are in voxels of the finest axis and converted per axis
//! with the voxel spacing, so a physically isotropic blur stays isotropic on anisotropic
//! voxels, and derivatives are taken per finest-voxel length on every axis. Boundaries are
//! scipy's "reflect". Gaussians are truncated at 4 sigma (scipy's default).
//!
//! Derivative kernels are normalised on the discrete grid so that the first-derivative kernel
//! returns the slope of a linear ramp exactly and the second-derivative kernel returns the
//! curvature of a quadratic exactly (vigra's normalisation), which is what the unit tests
//! check against analytic values.
//!
//! Large volumes are processed in tiles with a halo of the largest kernel radius: the
//! separable passes only mix values within the kernel radius, so the features of a tile's core
//! are bit-identical to those of the whole volume (tested).

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, check_spacing, relative_spacing, Shape};
use rayon::prelude::*;

mod filters;
use filters::{correlate_axis, minmax_box};
pub use filters::{gaussian_kernels, sym3_eigenvalues};

/// What a feature computes. Scales are in voxels of the finest axis.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureKind {
    /// The normalised grey value itself.
    Raw,
    /// Gaussian smoothing at `scale` = sigma.
    Gaussian,
    /// Magnitude of the gradient of the Gaussian-smoothed grey (sigma = `scale`): large on
    /// the grain/pore edge.
    GradientMagnitude,
    /// Laplacian of Gaussian (trace of the Hessian, sigma = `scale`): its sign tells the
    /// bright side of an edge from the dark side, which is how a classifier can move the
    /// boundary off the Otsu level.
    LaplacianOfGaussian,
    /// Difference of Gaussians G(sigma) - G(0.66 sigma) (ilastik's ratio): a band-pass.
    DifferenceOfGaussians,
    /// Largest eigenvalue of the Hessian of Gaussian (sigma = `scale`).
    HessianEigenvalue0,
    /// Middle eigenvalue of the Hessian of Gaussian.
    HessianEigenvalue1,
    /// Smallest eigenvalue of the Hessian of Gaussian: strongly negative inside bright
    /// thin structures, positive in thin dark gaps (the pore lines between touching grains).
    HessianEigenvalue2,
    /// Minimum of the raw grey over a box of half-width `scale` (Weka's "Minimum").
    LocalMin,
    /// Maximum of the raw grey over a box of half-width `scale` (Weka's "Maximum").
    LocalMax,
}

/// One feature: a kind and its scale (sigma or box half-width, voxels of the finest axis;
/// ignored for [`FeatureKind::Raw`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Feature {
    /// What is computed.
    pub kind: FeatureKind,
    /// Sigma or half-width in voxels of the finest axis.
    pub scale: f64,
}

impl Feature {
    /// Short name, e.g. `gaussian@1.6`.
    pub fn name(&self) -> String {
        let k = serde_json::to_value(self.kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        if self.kind == FeatureKind::Raw {
            k
        } else {
            format!("{k}@{}", self.scale)
        }
    }
}

/// ilastik's default scales (its 0.3 is the raw value here; 10 is left out: wider than most
/// grains of a sand scan and the widest kernel sets the tile halo).
pub const DEFAULT_SIGMAS: [f64; 5] = [0.7, 1.0, 1.6, 3.5, 5.0];
/// Half-widths of the local min / max boxes.
pub const DEFAULT_MINMAX_RADII: [f64; 2] = [1.0, 2.0];
/// ilastik's ratio for the inner Gaussian of the difference of Gaussians.
pub const DOG_RATIO: f64 = 0.66;

/// The default bank: raw; at every sigma of [`DEFAULT_SIGMAS`]: Gaussian, gradient magnitude,
/// LoG, DoG and the three Hessian eigenvalues; local min and max at [`DEFAULT_MINMAX_RADII`]
/// (40 features).
pub fn default_bank() -> Vec<Feature> {
    let mut b = vec![Feature {
        kind: FeatureKind::Raw,
        scale: 0.0,
    }];
    for &s in &DEFAULT_SIGMAS {
        for kind in [
            FeatureKind::Gaussian,
            FeatureKind::GradientMagnitude,
            FeatureKind::LaplacianOfGaussian,
            FeatureKind::DifferenceOfGaussians,
            FeatureKind::HessianEigenvalue0,
            FeatureKind::HessianEigenvalue1,
            FeatureKind::HessianEigenvalue2,
        ] {
            b.push(Feature { kind, scale: s });
        }
    }
    for &r in &DEFAULT_MINMAX_RADII {
        for kind in [FeatureKind::LocalMin, FeatureKind::LocalMax] {
            b.push(Feature { kind, scale: r });
        }
    }
    b
}

/// Checks a bank: not empty, scales finite and in a sane range.
pub fn check_bank(bank: &[Feature]) -> Result<()> {
    if bank.is_empty() {
        return Err(SegmentError::InvalidParameter {
            name: "feature bank",
            reason: "no feature".into(),
        });
    }
    for f in bank {
        let ok = match f.kind {
            FeatureKind::Raw => true,
            FeatureKind::LocalMin | FeatureKind::LocalMax => {
                f.scale.is_finite() && f.scale >= 0.0 && f.scale <= 50.0
            }
            _ => f.scale.is_finite() && f.scale > 0.0 && f.scale <= 50.0,
        };
        if !ok {
            return Err(SegmentError::InvalidParameter {
                name: "feature scale",
                reason: format!(
                    "{:?} at scale {} (must be in (0, 50] voxels)",
                    f.kind, f.scale
                ),
            });
        }
    }
    Ok(())
}

/// Gaussian kernel radius (voxels of one axis) for a sigma in voxels of that axis.
fn radius(sigma: f64) -> usize {
    (4.0 * sigma + 0.5) as usize
}

/// Per-axis sigma in voxels of each axis for a sigma in voxels of the finest axis.
fn axis_sigmas(s: f64, rel: [f64; 3]) -> [f64; 3] {
    [s / rel[0], s / rel[1], s / rel[2]]
}

/// Per-axis box half-width for a min/max feature.
fn axis_box(r: f64, rel: [f64; 3]) -> [usize; 3] {
    [0, 1, 2].map(|a| (r / rel[a] + 1e-9).floor() as usize)
}

/// Halo (voxels per axis) that makes tiled features equal to whole-volume ones.
pub fn halo(bank: &[Feature], spacing: [f64; 3]) -> [usize; 3] {
    let (rel, _) = relative_spacing(spacing);
    let mut h = [0usize; 3];
    for f in bank {
        let r = match f.kind {
            FeatureKind::Raw => [0; 3],
            FeatureKind::LocalMin | FeatureKind::LocalMax => axis_box(f.scale, rel),
            _ => axis_sigmas(f.scale, rel).map(radius),
        };
        for a in 0..3 {
            h[a] = h[a].max(r[a]);
        }
    }
    h
}

/// Computes `bank` on a whole (tile of a) volume of normalised grey values. Returns one
/// vector per feature, in bank order, each `shape` voxels, C order.
pub fn compute_features(
    grey: &[f32],
    shape: Shape,
    spacing: [f64; 3],
    bank: &[Feature],
) -> Result<Vec<Vec<f32>>> {
    check_shape(grey.len(), shape)?;
    check_spacing(spacing)?;
    check_bank(bank)?;
    if let Some(i) = grey.iter().position(|v| !v.is_finite()) {
        return Err(SegmentError::NonFinite {
            index: i,
            value: grey[i] as f64,
        });
    }
    let (rel, _) = relative_spacing(spacing);
    let mut out: Vec<Option<Vec<f32>>> = vec![None; bank.len()];
    // Raw and box features.
    for (i, f) in bank.iter().enumerate() {
        match f.kind {
            FeatureKind::Raw => out[i] = Some(grey.to_vec()),
            FeatureKind::LocalMin | FeatureKind::LocalMax => {
                out[i] = Some(minmax_box(
                    grey,
                    shape,
                    axis_box(f.scale, rel),
                    f.kind == FeatureKind::LocalMax,
                ))
            }
            _ => {}
        }
    }
    // Gaussian-derivative features, grouped by sigma so the derivatives are computed once.
    let mut sigmas: Vec<f64> = bank
        .iter()
        .filter(|f| {
            !matches!(
                f.kind,
                FeatureKind::Raw | FeatureKind::LocalMin | FeatureKind::LocalMax
            )
        })
        .map(|f| f.scale)
        .collect();
    sigmas.sort_by(|a, b| a.total_cmp(b));
    sigmas.dedup();
    for &s in &sigmas {
        let wanted: Vec<usize> = (0..bank.len())
            .filter(|&i| bank[i].scale == s && out[i].is_none())
            .collect();
        let kinds: Vec<FeatureKind> = wanted.iter().map(|&i| bank[i].kind).collect();
        let need_grad = kinds.contains(&FeatureKind::GradientMagnitude);
        let need_hess = kinds.iter().any(|k| {
            matches!(
                k,
                FeatureKind::LaplacianOfGaussian
                    | FeatureKind::HessianEigenvalue0
                    | FeatureKind::HessianEigenvalue1
                    | FeatureKind::HessianEigenvalue2
            )
        });
        let need_eig = kinds.iter().any(|k| {
            matches!(
                k,
                FeatureKind::HessianEigenvalue0
                    | FeatureKind::HessianEigenvalue1
                    | FeatureKind::HessianEigenvalue2
            )
        });
        let need_g = kinds.contains(&FeatureKind::Gaussian)
            || kinds.contains(&FeatureKind::DifferenceOfGaussians);
        let d = derivatives(
            grey,
            shape,
            axis_sigmas(s, rel),
            need_g,
            need_grad,
            need_hess,
        );
        let n = grey.len();
        // Physical derivative per finest-voxel length: d/dx_phys = (1 / rel) d/di.
        let grad_mag = need_grad.then(|| {
            let (gz, gy, gx) = (&d[idx(1, 0, 0)], &d[idx(0, 1, 0)], &d[idx(0, 0, 1)]);
            let (sz, sy, sx) = (1.0 / rel[0], 1.0 / rel[1], 1.0 / rel[2]);
            (0..n)
                .into_par_iter()
                .map(|i| {
                    let (a, b, c) = (gz[i] as f64 * sz, gy[i] as f64 * sy, gx[i] as f64 * sx);
                    (a * a + b * b + c * c).sqrt() as f32
                })
                .collect::<Vec<f32>>()
        });
        let hess = |i: usize| -> [f64; 6] {
            let h = |oz: usize, oy: usize, ox: usize| {
                d[idx(oz, oy, ox)][i] as f64
                    / (rel[0].powi(oz as i32) * rel[1].powi(oy as i32) * rel[2].powi(ox as i32))
            };
            // zz, yy, xx, zy, zx, yx
            [
                h(2, 0, 0),
                h(0, 2, 0),
                h(0, 0, 2),
                h(1, 1, 0),
                h(1, 0, 1),
                h(0, 1, 1),
            ]
        };
        let eig = need_eig.then(|| {
            let mut e = vec![[0f32; 3]; n];
            e.par_iter_mut().enumerate().for_each(|(i, o)| {
                let [a, b, c, dd, ee, ff] = hess(i);
                let v = sym3_eigenvalues(a, b, c, dd, ee, ff);
                *o = [v[0] as f32, v[1] as f32, v[2] as f32];
            });
            e
        });
        let dog_inner = kinds
            .contains(&FeatureKind::DifferenceOfGaussians)
            .then(|| smooth(grey, shape, axis_sigmas(s * DOG_RATIO, rel)));
        for &i in &wanted {
            let v = match bank[i].kind {
                FeatureKind::Gaussian => d[idx(0, 0, 0)].clone(),
                FeatureKind::GradientMagnitude => grad_mag.clone().unwrap_or_default(),
                FeatureKind::LaplacianOfGaussian => (0..n)
                    .into_par_iter()
                    .map(|j| {
                        let h = hess(j);
                        (h[0] + h[1] + h[2]) as f32
                    })
                    .collect(),
                FeatureKind::DifferenceOfGaussians => {
                    let g = &d[idx(0, 0, 0)];
                    let inner = dog_inner.as_deref().unwrap_or(&[]);
                    g.par_iter()
                        .zip(inner.par_iter())
                        .map(|(a, b)| a - b)
                        .collect()
                }
                FeatureKind::HessianEigenvalue0
                | FeatureKind::HessianEigenvalue1
                | FeatureKind::HessianEigenvalue2 => {
                    let k = match bank[i].kind {
                        FeatureKind::HessianEigenvalue0 => 0,
                        FeatureKind::HessianEigenvalue1 => 1,
                        _ => 2,
                    };
                    eig.as_ref()
                        .map(|e| e.par_iter().map(|v| v[k]).collect())
                        .unwrap_or_default()
                }
                _ => unreachable!("raw and box features are done above"),
            };
            out[i] = Some(v);
        }
    }
    Ok(out.into_iter().map(|v| v.unwrap_or_default()).collect())
}

/// Index of the derivative of orders (oz, oy, ox), oz + oy + ox <= 2, in [`derivatives`]' output.
fn idx(oz: usize, oy: usize, ox: usize) -> usize {
    // (0,0,0) (0,0,1) (0,0,2) (0,1,0) (0,1,1) (0,2,0) (1,0,0) (1,0,1) (1,1,0) (2,0,0)
    match (oz, oy, ox) {
        (0, 0, 0) => 0,
        (0, 0, 1) => 1,
        (0, 0, 2) => 2,
        (0, 1, 0) => 3,
        (0, 1, 1) => 4,
        (0, 2, 0) => 5,
        (1, 0, 0) => 6,
        (1, 0, 1) => 7,
        (1, 1, 0) => 8,
        (2, 0, 0) => 9,
        _ => unreachable!("derivative order above 2"),
    }
}

fn smooth(grey: &[f32], shape: Shape, s: [f64; 3]) -> Vec<f32> {
    let mut v = grey.to_vec();
    for axis in [2usize, 1, 0] {
        let k = gaussian_kernels(s[axis]);
        correlate_axis(&mut v, shape, axis, &k[0]);
    }
    v
}

/// Gaussian derivatives of orders up to 2 (in index units of each axis), sharing the x and y
/// passes between the orders that need them. Entries not needed are left empty.
fn derivatives(
    grey: &[f32],
    shape: Shape,
    s: [f64; 3],
    need_g: bool,
    need_grad: bool,
    need_hess: bool,
) -> Vec<Vec<f32>> {
    let kz = gaussian_kernels(s[0]);
    let ky = gaussian_kernels(s[1]);
    let kx = gaussian_kernels(s[2]);
    let wanted = |oz: usize, oy: usize, ox: usize| {
        let o = oz + oy + ox;
        (o == 0 && need_g) || (o == 1 && need_grad) || (o == 2 && need_hess)
    };
    let mut out = vec![Vec::new(); 10];
    for ox in 0..=2usize {
        if !(0..=2 - ox).any(|oy| (0..=2 - ox - oy).any(|oz| wanted(oz, oy, ox))) {
            continue;
        }
        let mut xs = grey.to_vec();
        correlate_axis(&mut xs, shape, 2, &kx[ox]);
        for oy in 0..=2 - ox {
            if !(0..=2 - ox - oy).any(|oz| wanted(oz, oy, ox)) {
                continue;
            }
            let mut xy = xs.clone();
            correlate_axis(&mut xy, shape, 1, &ky[oy]);
            for oz in 0..=2 - ox - oy {
                if !wanted(oz, oy, ox) {
                    continue;
                }
                let mut v = xy.clone();
                correlate_axis(&mut v, shape, 0, &kz[oz]);
                out[idx(oz, oy, ox)] = v;
            }
        }
    }
    out
}

/// A box of a volume: `start` and `end` (exclusive) per axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// First voxel per axis (z, y, x).
    pub start: [usize; 3],
    /// One past the last voxel per axis.
    pub end: [usize; 3],
}

impl Region {
    /// Shape of the box.
    pub fn shape(&self) -> Shape {
        [0, 1, 2].map(|a| self.end[a] - self.start[a])
    }
    /// Voxels in the box.
    pub fn len(&self) -> usize {
        self.shape().iter().product()
    }
    /// True when the box holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Features of the voxels of `core` (a box of the volume), computed on the box grown by the
/// bank's [`halo`] (clipped to the volume), then cut back to the core: equal to computing the
/// whole volume and cutting. `norm` maps a grey value to the normalised one.
pub fn features_of_region<T: crate::grey::Grey>(
    grey: &[T],
    shape: Shape,
    spacing: [f64; 3],
    bank: &[Feature],
    core: Region,
    norm: impl Fn(f64) -> f32 + Sync,
) -> Result<Vec<Vec<f32>>> {
    check_shape(grey.len(), shape)?;
    for a in 0..3 {
        if core.start[a] >= core.end[a] || core.end[a] > shape[a] {
            return Err(SegmentError::InvalidParameter {
                name: "region",
                reason: format!("{core:?} is empty or outside the volume {shape:?}"),
            });
        }
    }
    let h = halo(bank, spacing);
    let outer = Region {
        start: [0, 1, 2].map(|a| core.start[a].saturating_sub(h[a])),
        end: [0, 1, 2].map(|a| (core.end[a] + h[a]).min(shape[a])),
    };
    let os = outer.shape();
    let [_, ny, nx] = shape;
    let mut sub = vec![0f32; outer.len()];
    sub.par_chunks_mut(os[2]).enumerate().for_each(|(r, row)| {
        let z = outer.start[0] + r / os[1];
        let y = outer.start[1] + r % os[1];
        let base = (z * ny + y) * nx + outer.start[2];
        for (o, v) in row.iter_mut().zip(&grey[base..base + os[2]]) {
            *o = norm(v.to_f64());
        }
    });
    let feats = compute_features(&sub, os, spacing, bank)?;
    let cs = core.shape();
    let off = [0, 1, 2].map(|a| core.start[a] - outer.start[a]);
    Ok(feats
        .into_par_iter()
        .map(|f| {
            let mut c = Vec::with_capacity(core.len());
            for z in 0..cs[0] {
                for y in 0..cs[1] {
                    let base = ((z + off[0]) * os[1] + y + off[1]) * os[2] + off[2];
                    c.extend_from_slice(&f[base..base + cs[2]]);
                }
            }
            c
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vol(shape: Shape, f: impl Fn(f64, f64, f64) -> f64) -> Vec<f32> {
        let mut v = Vec::new();
        for z in 0..shape[0] {
            for y in 0..shape[1] {
                for x in 0..shape[2] {
                    v.push(f(z as f64, y as f64, x as f64) as f32);
                }
            }
        }
        v
    }

    fn one(kind: FeatureKind, scale: f64) -> Vec<Feature> {
        vec![Feature { kind, scale }]
    }

    #[test]
    fn kernels_have_the_grid_moments() {
        for s in [0.7, 1.0, 1.6, 3.5] {
            let [k0, k1, k2] = gaussian_kernels(s);
            let r = (k0.len() / 2) as f64;
            let m = |k: &[f64], p: i32| -> f64 {
                k.iter()
                    .enumerate()
                    .map(|(i, v)| v * (i as f64 - r).powi(p))
                    .sum()
            };
            assert!((m(&k0, 0) - 1.0).abs() < 1e-12);
            assert!(m(&k1, 0).abs() < 1e-12 && (m(&k1, 1) - 1.0).abs() < 1e-12);
            assert!(m(&k2, 0).abs() < 1e-12 && (m(&k2, 2) / 2.0 - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn gaussian_of_a_constant_is_the_constant() {
        let shape = [5, 7, 9];
        let g = vol(shape, |_, _, _| 0.37);
        for s in [0.7, 1.6, 5.0] {
            let f = compute_features(&g, shape, [1.0; 3], &one(FeatureKind::Gaussian, s)).unwrap();
            assert!(f[0].iter().all(|v| (v - 0.37).abs() < 1e-6), "sigma {s}");
            // Every derivative of a constant vanishes.
            for k in [
                FeatureKind::GradientMagnitude,
                FeatureKind::LaplacianOfGaussian,
                FeatureKind::DifferenceOfGaussians,
                FeatureKind::HessianEigenvalue2,
            ] {
                let f = compute_features(&g, shape, [1.0; 3], &one(k, s)).unwrap();
                assert!(f[0].iter().all(|v| v.abs() < 1e-6), "{k:?} sigma {s}");
            }
        }
    }

    #[test]
    fn gradient_of_a_linear_ramp_is_its_slope_with_anisotropy() {
        // z voxels twice as long as y, x: grey = 0.02 z_phys + 0.03 y + 0.01 x with
        // z_phys = 2 z (finest-voxel units). Gradient magnitude sqrt(0.02^2+0.03^2+0.01^2).
        let shape = [20, 30, 30];
        let g = vol(shape, |z, y, x| 0.02 * 2.0 * z + 0.03 * y + 0.01 * x);
        let want = (0.02f64.powi(2) + 0.03f64.powi(2) + 0.01f64.powi(2)).sqrt();
        let sp = [2e-6, 1e-6, 1e-6];
        let f = compute_features(&g, shape, sp, &one(FeatureKind::GradientMagnitude, 1.6)).unwrap();
        // Away from the reflecting faces (radius 7 in y, x; 4 in z at sigma 0.8 z-voxels).
        for z in 5..15 {
            for y in 8..22 {
                for x in 8..22 {
                    let v = f[0][(z * 30 + y) * 30 + x] as f64;
                    assert!((v - want).abs() < 1e-5, "{v} vs {want} at {z},{y},{x}");
                }
            }
        }
    }

    #[test]
    fn hessian_eigenvalues_of_a_quadratic_are_exact() {
        // grey = a z^2 + b y^2 + c x^2 + e y x: Hessian [[2a,0,0],[0,2b,e],[0,e,2c]].
        let (a, b, c, e) = (0.003, -0.002, 0.001, 0.0015);
        let shape = [24, 24, 24];
        let g = vol(shape, |z, y, x| {
            let (z, y, x) = (z - 12.0, y - 12.0, x - 12.0);
            a * z * z + b * y * y + c * x * x + e * y * x
        });
        // Analytic eigenvalues: 2a and those of [[2b, e], [e, 2c]].
        let (m, d) = (b + c, ((b - c).powi(2) + e * e).sqrt());
        let mut want = [2.0 * a, m + d, m - d];
        want.sort_by(|x, y| y.total_cmp(x));
        let bank = vec![
            Feature {
                kind: FeatureKind::HessianEigenvalue0,
                scale: 1.0,
            },
            Feature {
                kind: FeatureKind::HessianEigenvalue1,
                scale: 1.0,
            },
            Feature {
                kind: FeatureKind::HessianEigenvalue2,
                scale: 1.0,
            },
            Feature {
                kind: FeatureKind::LaplacianOfGaussian,
                scale: 1.0,
            },
        ];
        let f = compute_features(&g, shape, [1.0; 3], &bank).unwrap();
        let i = (12 * 24 + 11) * 24 + 13;
        for k in 0..3 {
            assert!(
                (f[k][i] as f64 - want[k]).abs() < 1e-6,
                "{k}: {} vs {}",
                f[k][i],
                want[k]
            );
        }
        assert!((f[3][i] as f64 - 2.0 * (a + b + c)).abs() < 1e-6);
    }

    #[test]
    fn eigenvalues_match_a_known_matrix() {
        // [[2,1,0],[1,2,0],[0,0,5]]: eigenvalues 5, 3, 1.
        let v = sym3_eigenvalues(2.0, 2.0, 5.0, 1.0, 0.0, 0.0);
        for (g, w) in v.iter().zip([5.0, 3.0, 1.0]) {
            assert!((g - w).abs() < 1e-12, "{v:?}");
        }
        assert_eq!(
            sym3_eigenvalues(1.0, 3.0, 2.0, 0.0, 0.0, 0.0),
            [3.0, 2.0, 1.0]
        );
    }

    #[test]
    fn local_min_max_of_a_ramp_are_the_shifted_ramp() {
        let shape = [1, 1, 12];
        let g = vol(shape, |_, _, x| x);
        let bank = vec![
            Feature {
                kind: FeatureKind::LocalMin,
                scale: 2.0,
            },
            Feature {
                kind: FeatureKind::LocalMax,
                scale: 2.0,
            },
        ];
        let f = compute_features(&g, shape, [1.0; 3], &bank).unwrap();
        for (x, (lo, hi)) in f[0].iter().zip(&f[1]).enumerate().take(10).skip(2) {
            assert_eq!(*lo, (x - 2) as f32);
            assert_eq!(*hi, (x + 2) as f32);
        }
    }

    #[test]
    fn tiles_equal_the_whole_volume() {
        // Halo [4, 6, 6] for this bank: the core below is cut on both sides in y, at one end
        // in z (the other end is the volume face) and at one end in x, so every case of the
        // halo argument is exercised.
        let shape = [14, 40, 33];
        let g: Vec<u8> = (0..shape.iter().product::<usize>())
            .map(|i| ((i * 2654435761) >> 7) as u8)
            .collect();
        let sp = [1.5e-6, 1e-6, 1e-6];
        let bank: Vec<Feature> = default_bank()
            .into_iter()
            .filter(|f| f.scale <= 1.6)
            .collect();
        assert_eq!(halo(&bank, sp), [4, 6, 6]);
        let norm = |v: f64| (v / 255.0) as f32;
        let whole = Region {
            start: [0; 3],
            end: shape,
        };
        let all = features_of_region(&g, shape, sp, &bank, whole, norm).unwrap();
        let core = Region {
            start: [3, 11, 5],
            end: [9, 30, 20],
        };
        let part = features_of_region(&g, shape, sp, &bank, core, norm).unwrap();
        let cs = core.shape();
        for (fa, fp) in all.iter().zip(&part) {
            for z in 0..cs[0] {
                for y in 0..cs[1] {
                    for x in 0..cs[2] {
                        let w = ((z + 3) * 40 + y + 11) * 33 + x + 5;
                        assert_eq!(fa[w].to_bits(), fp[(z * cs[1] + y) * cs[2] + x].to_bits());
                    }
                }
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let bank = default_bank();
        assert!(compute_features(&[0.0; 8], [2, 2, 3], [1.0; 3], &bank).is_err());
        assert!(compute_features(&[f32::NAN; 8], [2, 2, 2], [1.0; 3], &bank).is_err());
        assert!(compute_features(
            &[0.0; 8],
            [2, 2, 2],
            [1.0; 3],
            &one(FeatureKind::Gaussian, -1.0)
        )
        .is_err());
        assert!(compute_features(&[0.0; 8], [2, 2, 2], [1.0; 3], &[]).is_err());
    }
}
