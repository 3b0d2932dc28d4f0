//! 3D box-counting fractal dimension of a binary object.
//!
//! F_D is the least-squares slope of ln N(r) against ln(1/r), N(r) the number of grid boxes
//! of side r voxels that the object occupies. The paper counts "cubes containing the object"
//! for r from 1 voxel to half the object (a mass count on r = 1, 2, 4, ...); PoreSpy counts
//! boxes holding both phases (boundary), BoneJ counts the hollowed outline and minimises over
//! grid shifts. All of these are options here, and every result carries N(r), the local
//! slopes and R² so that a dimension is never reported without its evidence.
//!
//! Counting works on the object packed into bits, 64 voxels a word, with the "holds object"
//! and "all object" tests of every box reduced separably along y and z by word-wide OR and
//! AND and then read at box origins (see [`crate::box_occupancy`]): a size r costs about
//! N/64 word operations plus a few per box, for any r, powers of two or not.

pub use crate::box_occupancy::CountMode;
use crate::box_occupancy::{min_box_count, PackedRegion, Scratch};
use crate::error::{check_grid, MorphError};

/// Box sizes in voxels.
#[derive(Clone, Debug, PartialEq)]
pub enum SizeLadder {
    /// 1, 2, 4, 8, ...
    Pow2,
    /// round(F^k) for k = 0, 1, ..., duplicates removed (F > 1).
    Geometric(f64),
    /// Exactly these sizes (sorted, deduplicated).
    List(Vec<usize>),
}

/// Largest box size of a ladder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MaxSize {
    /// Half the object's largest bounding-box extent (the paper: "1/2 of the entire volume").
    Half,
    /// At most this many voxels.
    Voxels(usize),
}

/// Where the box grid starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Anchor {
    /// At the object's bounding-box corner, so the result does not depend on where the
    /// object sits in the volume (default).
    #[serde(rename = "bbox")]
    #[cfg_attr(feature = "clap", value(name = "bbox"))]
    BoundingBox,
    /// At voxel (0, 0, 0) of the array (PoreSpy, Moisy).
    Array,
}

/// Options of [`box_count`].
#[derive(Clone, Debug, PartialEq)]
pub struct BoxCountOptions {
    /// What a box must contain to be counted.
    pub mode: CountMode,
    /// The box sizes tried.
    pub sizes: SizeLadder,
    /// Largest box size, relative to the object.
    pub max_size: MaxSize,
    /// Where the box grid starts.
    pub anchor: Anchor,
    /// Grid offsets tried per axis and size (1 = the anchored grid only). With k > 1 the
    /// offsets floor(i r / k), i < k, are tried on every axis and the smallest N(r) kept
    /// (BoneJ's shift minimisation): aligned counts are the least biased.
    pub offsets: usize,
    /// Fit only sizes in [A, B] voxels (inclusive); None = all sizes.
    pub fit_range: Option<(usize, usize)>,
}

impl Default for BoxCountOptions {
    /// The paper's procedure: mass count, sizes 1, 2, 4, ... up to half the object's extent,
    /// grid at the bounding box, no offsets, all sizes fitted.
    fn default() -> Self {
        BoxCountOptions {
            mode: CountMode::Mass,
            sizes: SizeLadder::Pow2,
            max_size: MaxSize::Half,
            anchor: Anchor::BoundingBox,
            offsets: 1,
            fit_range: None,
        }
    }
}

impl BoxCountOptions {
    /// Checks the parameters that do not depend on the object: offsets in 1..=4096, a
    /// geometric factor > 1, no zero size in a list, a non-empty fit range, a max size >= 1.
    pub fn validate(&self) -> Result<(), MorphError> {
        if self.offsets == 0 || self.offsets > 4096 {
            return Err(MorphError::InvalidParameter {
                name: "offsets",
                reason: format!("{} (expected 1 to 4096)", self.offsets),
            });
        }
        match &self.sizes {
            SizeLadder::Geometric(f) if !(f.is_finite() && *f > 1.0) => {
                return Err(MorphError::InvalidParameter {
                    name: "sizes",
                    reason: format!("geometric factor {f} must be > 1"),
                });
            }
            SizeLadder::List(l) if l.contains(&0) || l.is_empty() => {
                return Err(MorphError::InvalidParameter {
                    name: "sizes",
                    reason: format!("{l:?}: sizes must be >= 1 voxel"),
                });
            }
            _ => {}
        }
        if let MaxSize::Voxels(0) = self.max_size {
            return Err(MorphError::InvalidParameter {
                name: "max_size",
                reason: "0 voxels".into(),
            });
        }
        if let Some((a, b)) = self.fit_range {
            if a > b || b == 0 {
                return Err(MorphError::InvalidParameter {
                    name: "fit_range",
                    reason: format!("{a}:{b} is empty"),
                });
            }
        }
        Ok(())
    }
}

/// Result of [`box_count`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BoxCountResult {
    /// Box sizes r, voxels, ascending.
    pub sizes_vox: Vec<usize>,
    /// N(r): boxes counted at each size.
    pub counts: Vec<u64>,
    /// -Δ ln N / Δ ln r between consecutive sizes (length n - 1).
    pub local_slopes: Vec<f64>,
    /// Fitted box-counting dimension (NaN when fewer than two sizes were fitted).
    pub fd: f64,
    /// Coefficient of determination of the log-log fit.
    pub r2: f64,
    /// Number of sizes in the fit.
    pub n_fit: usize,
    /// Sizes larger than the object's extent (counted, not fitted).
    pub n_beyond_object: usize,
    /// The object's largest bounding-box extent, voxels.
    pub object_extent_vox: usize,
}

/// Box-counting dimension of the non-zero voxels of `mask` ((z, y, x), C order), in voxel
/// units (isotropic voxels assumed: with anisotropic ones re-voxelise first, e.g. through
/// [`crate::mesh_to_voxels`]). Voxels outside the array count as background. Errors on an
/// empty object, a size ladder with no admissible size, or bad parameters.
///
/// F_D is the slope of ln N(r) against ln(1/r) over the box sizes r (the paper's Eq. 5).
///
/// # Examples
///
/// A solid 16^3 cube: N(r) = (16 / r)^3 for r = 1, 2, 4, 8, so F_D = 3 exactly.
///
/// ```
/// use grainbreak_morph::{box_count, BoxCountOptions};
/// let mask = vec![1u8; 16 * 16 * 16];
/// let r = box_count(&mask, [16, 16, 16], &BoxCountOptions::default()).unwrap();
/// assert_eq!(r.counts[..4], [4096, 512, 64, 8]);
/// assert!((r.fd - 3.0).abs() < 1e-12 && (r.r2 - 1.0).abs() < 1e-12);
/// ```
pub fn box_count(
    mask: &[u8],
    shape: [usize; 3],
    opts: &BoxCountOptions,
) -> Result<BoxCountResult, MorphError> {
    check_grid(mask.len(), shape, [1.0; 3])?;
    if opts.offsets == 0 || opts.offsets > 4096 {
        return Err(MorphError::InvalidParameter {
            name: "offsets",
            reason: format!("{} (expected 1 to 4096)", opts.offsets),
        });
    }
    let Some((packed, (lo, hi))) = PackedRegion::pack(mask, shape) else {
        return Err(MorphError::EmptyObject);
    };
    let origin = match opts.anchor {
        Anchor::BoundingBox => lo,
        Anchor::Array => [0; 3],
    };
    let ext: [usize; 3] = std::array::from_fn(|k| hi[k] + 1 - origin[k]);
    let max_ext = (0..3).map(|k| hi[k] + 1 - lo[k]).max().unwrap();
    let max_size = match opts.max_size {
        MaxSize::Half => (max_ext / 2).max(1),
        MaxSize::Voxels(n) if n >= 1 => n,
        MaxSize::Voxels(n) => {
            return Err(MorphError::InvalidParameter {
                name: "max_size",
                reason: format!("{n}"),
            })
        }
    };
    let sizes = ladder(&opts.sizes, max_size)?;
    let mut packed = packed.region(origin, ext);
    if opts.mode == CountMode::Outline {
        packed = packed.into_outline();
    }
    let mut counts = Vec::with_capacity(sizes.len());
    let mut scratch = Scratch::default();
    for &s in &sizes {
        let mut offs: Vec<usize> = (0..opts.offsets).map(|i| i * s / opts.offsets).collect();
        offs.dedup();
        counts.push(min_box_count(&packed, s, &offs, opts.mode, &mut scratch));
    }
    let local_slopes = (1..sizes.len())
        .map(|i| {
            -((counts[i] as f64).ln() - (counts[i - 1] as f64).ln())
                / ((sizes[i] as f64).ln() - (sizes[i - 1] as f64).ln())
        })
        .collect();
    let (a, b) = opts.fit_range.unwrap_or((1, usize::MAX));
    if a > b {
        return Err(MorphError::InvalidParameter {
            name: "fit_range",
            reason: format!("{a}:{b} is empty"),
        });
    }
    let pts: Vec<(f64, f64)> = sizes
        .iter()
        .zip(&counts)
        // Invariant: only boxes no larger than the object are fitted. A larger box covers it
        // with one to eight boxes whatever its size, so such points lie on a flat line and drag
        // F_D towards 0 (sizes 1, 2, 1e8 gave 0.37); their counts are still reported.
        .filter(|(s, c)| **s >= a && **s <= b && **s <= max_ext && **c > 0)
        .map(|(s, c)| (-(*s as f64).ln(), (*c as f64).ln()))
        .collect();
    let (fd, r2) = fit_line(&pts);
    let n_beyond_object = sizes.iter().filter(|&&s| s > max_ext).count();
    Ok(BoxCountResult {
        sizes_vox: sizes,
        counts,
        local_slopes,
        fd,
        r2,
        n_fit: pts.len(),
        n_beyond_object,
        object_extent_vox: max_ext,
    })
}

/// The sizes of a ladder up to `max`.
pub fn ladder(l: &SizeLadder, max: usize) -> Result<Vec<usize>, MorphError> {
    let mut v: Vec<usize> = match l {
        SizeLadder::Pow2 => std::iter::successors(Some(1usize), |s| s.checked_mul(2))
            .take_while(|s| *s <= max)
            .collect(),
        SizeLadder::Geometric(f) => {
            if !(f.is_finite() && *f > 1.0) {
                return Err(MorphError::InvalidParameter {
                    name: "sizes",
                    reason: format!("geometric factor {f} must be > 1"),
                });
            }
            let mut out = Vec::new();
            let mut x = 1.0f64;
            while x.round() as usize <= max {
                out.push(x.round() as usize);
                x *= f;
            }
            out
        }
        SizeLadder::List(s) => {
            if s.contains(&0) {
                return Err(MorphError::InvalidParameter {
                    name: "sizes",
                    reason: "box size 0".into(),
                });
            }
            s.iter()
                .copied()
                .filter(|x| *x <= max || matches!(l, SizeLadder::List(_)))
                .collect()
        }
    };
    v.sort_unstable();
    v.dedup();
    if v.len() < 2 {
        return Err(MorphError::InvalidParameter {
            name: "sizes",
            reason: format!(
                "only {} box size(s) available up to {max} voxels; at least 2 are needed",
                v.len()
            ),
        });
    }
    Ok(v)
}

/// Least-squares slope and R² of y on x (NaN slope with fewer than two points). A
/// perfectly flat set (all y equal) has slope 0 and R² 1.
pub(crate) fn fit_line(p: &[(f64, f64)]) -> (f64, f64) {
    let n = p.len() as f64;
    if p.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let mx = p.iter().map(|q| q.0).sum::<f64>() / n;
    let my = p.iter().map(|q| q.1).sum::<f64>() / n;
    let sxx: f64 = p.iter().map(|q| (q.0 - mx).powi(2)).sum();
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    let syy: f64 = p.iter().map(|q| (q.1 - my).powi(2)).sum();
    if sxx == 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let slope = sxy / sxx;
    let r2 = if syy == 0.0 {
        1.0
    } else {
        (sxy * sxy) / (sxx * syy)
    };
    (slope, r2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn menger(level: u32) -> (Vec<u8>, usize) {
        let n = 3usize.pow(level);
        let mut m = vec![0u8; n * n * n];
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let (mut a, mut b, mut c) = (x, y, z);
                    let mut keep = true;
                    while a > 0 || b > 0 || c > 0 {
                        let ones = (a % 3 == 1) as u8 + (b % 3 == 1) as u8 + (c % 3 == 1) as u8;
                        if ones >= 2 {
                            keep = false;
                            break;
                        }
                        a /= 3;
                        b /= 3;
                        c /= 3;
                    }
                    m[(z * n + y) * n + x] = keep as u8;
                }
            }
        }
        (m, n)
    }

    #[test]
    fn menger_sponge_level4() {
        let (m, n) = menger(4);
        let opts = BoxCountOptions {
            sizes: SizeLadder::List(vec![1, 3, 9, 27]),
            ..Default::default()
        };
        let r = box_count(&m, [n; 3], &opts).unwrap();
        assert_eq!(r.counts, vec![160000, 8000, 400, 20]);
        let exact = 20f64.ln() / 3f64.ln();
        assert!((r.fd - exact).abs() < 1e-12, "{}", r.fd);
        assert!((r.fd - 2.7268).abs() < 5e-5);
        assert!((r.r2 - 1.0).abs() < 1e-12);
        // Powers of two on the same sponge (analysis.md: 2.506).
        let p2 = box_count(&m, [n; 3], &BoxCountOptions::default()).unwrap();
        assert_eq!(p2.sizes_vox, vec![1, 2, 4, 8, 16, 32]);
        assert!((p2.fd - 2.506).abs() < 0.001, "pow2 {}", p2.fd);
    }

    #[test]
    fn sizes_beyond_the_object_are_not_fitted() {
        // A 10^3 cube: sizes 1 and 2 give F_D 3; a box of 1e8 voxels would count 1 and pull
        // the fit towards 0.
        let m = vec![1u8; 1000];
        let opts = |l: Vec<usize>| BoxCountOptions {
            sizes: SizeLadder::List(l),
            ..Default::default()
        };
        let ok = box_count(&m, [10; 3], &opts(vec![1, 2, 5])).unwrap();
        assert!((ok.fd - 3.0).abs() < 1e-12, "{}", ok.fd);
        let r = box_count(&m, [10; 3], &opts(vec![1, 2, 100_000_000])).unwrap();
        assert_eq!((r.counts[2], r.n_fit, r.n_beyond_object), (1, 2, 1));
        assert!((r.fd - 3.0).abs() < 1e-12, "{}", r.fd);
    }

    #[test]
    fn menger_shift_and_offset_minimisation() {
        // The sponge one voxel into an array anchored at (0, 0, 0): misaligned grids inflate
        // counts (analysis.md: 2.397); minimising over grid offsets restores 2.7268.
        let (m, n) = menger(4);
        let p = n + 1;
        let mut a = vec![0u8; p * p * p];
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    a[((z + 1) * p + y + 1) * p + x + 1] = m[(z * n + y) * n + x];
                }
            }
        }
        let base = BoxCountOptions {
            sizes: SizeLadder::List(vec![1, 3, 9, 27]),
            anchor: Anchor::Array,
            ..Default::default()
        };
        let shifted = box_count(&a, [p; 3], &base).unwrap();
        assert!((shifted.fd - 2.397).abs() < 0.001, "shifted {}", shifted.fd);
        let min = box_count(
            &a,
            [p; 3],
            &BoxCountOptions {
                offsets: 27,
                ..base
            },
        )
        .unwrap();
        assert!(
            (min.fd - 20f64.ln() / 3f64.ln()).abs() < 1e-12,
            "offset-minimised {}",
            min.fd
        );
    }

    #[test]
    fn sierpinski_tetrahedron_cube_plane() {
        let n = 64;
        let s: Vec<u8> = (0..n * n * n)
            .map(|i| ((i % n) ^ (i / n % n) ^ (i / (n * n))) == 0)
            .map(|b| b as u8)
            .collect();
        let r = box_count(&s, [n; 3], &BoxCountOptions::default()).unwrap();
        assert_eq!(r.sizes_vox, vec![1, 2, 4, 8, 16, 32]);
        assert!((r.fd - 2.0).abs() < 1e-12, "sierpinski {}", r.fd);
        let cube = vec![1u8; n * n * n];
        let r = box_count(&cube, [n; 3], &BoxCountOptions::default()).unwrap();
        assert!((r.fd - 3.0).abs() < 1e-12);
        let plane = vec![1u8; n * n];
        let r = box_count(&plane, [1, n, n], &BoxCountOptions::default()).unwrap();
        assert!((r.fd - 2.0).abs() < 1e-12);
        // Boundary and outline counts of a solid cube see its surface: dimension ~2.
        for mode in [CountMode::Boundary, CountMode::Outline] {
            let mut padded = vec![0u8; 66 * 66 * 66];
            for z in 1..65 {
                for y in 1..65 {
                    for x in 1..65 {
                        padded[(z * 66 + y) * 66 + x] = 1;
                    }
                }
            }
            // Anchored at the array, the grid is one voxel off the faces so boxes straddle them
            // (with a grid aligned to the faces no box holds both phases: N = 0).
            let o = BoxCountOptions {
                mode,
                anchor: Anchor::Array,
                ..Default::default()
            };
            let r = box_count(&padded, [66; 3], &o).unwrap();
            assert!((r.fd - 2.0).abs() < 0.1, "{mode:?} {} {:?}", r.fd, r.counts);
        }
    }

    /// N(s) by definition: every box of every grid offset visited voxel by voxel, outline
    /// voxels found on the whole array, voxels outside the region or the array background.
    fn brute_force(mask: &[u8], shape: [usize; 3], opts: &BoxCountOptions, s: usize) -> u64 {
        let [nz, ny, nx] = shape;
        let at = |z: isize, y: isize, x: isize| {
            z >= 0
                && y >= 0
                && x >= 0
                && (z as usize) < nz
                && (y as usize) < ny
                && (x as usize) < nx
                && mask[(z as usize * ny + y as usize) * nx + x as usize] != 0
        };
        let mut lo = [usize::MAX; 3];
        let mut hi = [0; 3];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    if at(z as isize, y as isize, x as isize) {
                        for (k, c) in [z, y, x].into_iter().enumerate() {
                            lo[k] = lo[k].min(c);
                            hi[k] = hi[k].max(c);
                        }
                    }
                }
            }
        }
        let origin = match opts.anchor {
            Anchor::BoundingBox => lo,
            Anchor::Array => [0; 3],
        };
        let ext: [usize; 3] = std::array::from_fn(|k| hi[k] + 1 - origin[k]);
        let counted = |z: isize, y: isize, x: isize| match opts.mode {
            CountMode::Mass | CountMode::Boundary => at(z, y, x),
            CountMode::Outline => {
                at(z, y, x)
                    && !(at(z - 1, y, x)
                        && at(z + 1, y, x)
                        && at(z, y - 1, x)
                        && at(z, y + 1, x)
                        && at(z, y, x - 1)
                        && at(z, y, x + 1))
            }
        };
        let mut offs: Vec<usize> = (0..opts.offsets).map(|i| i * s / opts.offsets).collect();
        offs.dedup();
        let mut best = u64::MAX;
        for &oz in &offs {
            for &oy in &offs {
                for &ox in &offs {
                    let o = [oz, oy, ox];
                    let nb: [usize; 3] = std::array::from_fn(|k| (ext[k] + o[k]).div_ceil(s));
                    let mut n = 0;
                    for bz in 0..nb[0] {
                        for by in 0..nb[1] {
                            for bx in 0..nb[2] {
                                // The box's voxels inside the region; the rest is background.
                                let b = [bz, by, bx];
                                let lo: [usize; 3] =
                                    std::array::from_fn(|k| (b[k] * s).saturating_sub(o[k]));
                                let hi: [usize; 3] =
                                    std::array::from_fn(|k| ((b[k] + 1) * s - o[k]).min(ext[k]));
                                let (mut obj, mut bg) = (false, (0..3).any(|k| hi[k] - lo[k] < s));
                                for z in lo[0]..hi[0] {
                                    for y in lo[1]..hi[1] {
                                        for x in lo[2]..hi[2] {
                                            let v = counted(
                                                (origin[0] + z) as isize,
                                                (origin[1] + y) as isize,
                                                (origin[2] + x) as isize,
                                            );
                                            obj |= v;
                                            bg |= !v;
                                        }
                                    }
                                }
                                let hit = match opts.mode {
                                    CountMode::Boundary => obj && bg,
                                    _ => obj,
                                };
                                n += hit as u64;
                            }
                        }
                    }
                    best = best.min(n);
                }
            }
        }
        best
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        /// The packed, separable counts equal the definition on random volumes, sizes and
        /// grid offsets, in every mode and anchor, rows longer than one 64-bit word included.
        #[test]
        fn fast_counts_equal_brute_force(
            nz in 1usize..9, ny in 1usize..9, nx in 1usize..140,
            density in 0.05f64..0.95, seed in 0u64..u64::MAX,
            sizes in proptest::collection::vec(1usize..9, 1..4),
            offsets in 1usize..5, mode in 0usize..3, array in proptest::bool::ANY,
        ) {
            // splitmix64: any non-zero byte is object, as in real masks.
            let mut state = seed;
            let mut next = move || {
                state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^ (z >> 31)
            };
            let n = nz * ny * nx;
            let mut mask: Vec<u8> = (0..n)
                .map(|_| {
                    let r = next();
                    if ((r >> 11) as f64) < density * (1u64 << 53) as f64 { (r as u8) | 1 } else { 0 }
                })
                .collect();
            mask[(next() % n as u64) as usize] = 7;
            let mut sizes = sizes;
            sizes.push(sizes[0] + 1);
            let opts = BoxCountOptions {
                mode: [CountMode::Mass, CountMode::Boundary, CountMode::Outline][mode],
                sizes: SizeLadder::List(sizes),
                anchor: if array { Anchor::Array } else { Anchor::BoundingBox },
                offsets,
                ..Default::default()
            };
            let r = box_count(&mask, [nz, ny, nx], &opts).unwrap();
            let want: Vec<u64> = r.sizes_vox.iter().map(|&s| brute_force(&mask, [nz, ny, nx], &opts, s)).collect();
            proptest::prop_assert_eq!(r.counts, want);
        }

        /// Long rows and boxes wider than a 64-bit word (runs with whole middle words), on
        /// nearly full and nearly empty volumes where "all object" boxes occur.
        #[test]
        fn wide_boxes_equal_brute_force(
            nz in 1usize..5, ny in 1usize..5, nx in 60usize..400,
            full in proptest::bool::ANY, seed in 0u64..u64::MAX,
            s0 in 2usize..200, offsets in 1usize..4, mode in 0usize..3, array in proptest::bool::ANY,
        ) {
            let mut state = seed;
            let n = nz * ny * nx;
            let mask: Vec<u8> = (0..n)
                .map(|i| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    let rare = (state >> 33) % 97 == 0;
                    (i == n / 2 || (full != rare)) as u8
                })
                .collect();
            let opts = BoxCountOptions {
                mode: [CountMode::Mass, CountMode::Boundary, CountMode::Outline][mode],
                sizes: SizeLadder::List(vec![1, s0.min(nx), 64, 65, 129]),
                anchor: if array { Anchor::Array } else { Anchor::BoundingBox },
                offsets,
                ..Default::default()
            };
            let r = box_count(&mask, [nz, ny, nx], &opts).unwrap();
            let want: Vec<u64> = r.sizes_vox.iter().map(|&s| brute_force(&mask, [nz, ny, nx], &opts, s)).collect();
            proptest::prop_assert_eq!(r.counts, want);
        }
    }

    #[test]
    fn same_counts_on_one_and_four_threads() {
        // Large enough (96^3) for the slab-parallel paths to split the work.
        let n = 96usize;
        let mask: Vec<u8> = (0..n * n * n)
            .map(|i| {
                let (z, y, x) = ((i / (n * n)) as f64, (i / n % n) as f64, (i % n) as f64);
                let r = ((z - 40.0).powi(2) + (y - 50.0).powi(2) + (x - 45.0).powi(2)).sqrt();
                (r < 38.0 + 6.0 * (x * 0.3).sin() * (y * 0.2).cos()) as u8
            })
            .collect();
        for mode in [CountMode::Mass, CountMode::Boundary, CountMode::Outline] {
            let opts = BoxCountOptions {
                mode,
                sizes: SizeLadder::Geometric(1.3),
                anchor: Anchor::Array,
                offsets: 3,
                ..Default::default()
            };
            let run = |t: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .unwrap()
                    .install(|| box_count(&mask, [n; 3], &opts).unwrap())
            };
            let one = run(1);
            assert_eq!(one, run(4), "{mode:?}");
            // One-voxel boxes never hold both phases; every other count is positive.
            let skip = (mode == CountMode::Boundary) as usize;
            assert_eq!(one.counts[0] == 0, skip == 1);
            assert!(
                one.counts[skip..].iter().all(|&c| c > 0),
                "{mode:?} {:?}",
                one.counts
            );
        }
    }

    #[test]
    fn bad_input() {
        let z = vec![0u8; 8];
        assert!(matches!(
            box_count(&z, [2, 2, 2], &BoxCountOptions::default()),
            Err(MorphError::EmptyObject)
        ));
        assert!(box_count(&z, [2, 2, 3], &BoxCountOptions::default()).is_err());
        let one = vec![1u8; 8];
        // A 2-voxel object has only size 1 up to half its extent.
        assert!(box_count(&one, [2, 2, 2], &BoxCountOptions::default()).is_err());
        let big = vec![1u8; 512];
        assert!(box_count(
            &big,
            [8; 3],
            &BoxCountOptions {
                sizes: SizeLadder::Geometric(0.5),
                ..Default::default()
            }
        )
        .is_err());
        assert!(box_count(
            &big,
            [8; 3],
            &BoxCountOptions {
                offsets: 0,
                ..Default::default()
            }
        )
        .is_err());
        assert!(box_count(
            &big,
            [8; 3],
            &BoxCountOptions {
                fit_range: Some((4, 2)),
                ..Default::default()
            }
        )
        .is_err());
    }
}
