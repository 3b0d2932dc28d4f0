//! Global thresholds: Otsu, multi-level Otsu, and the binarisation helper.

use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, min_max, Grey};
use rayon::prelude::*;

/// Histogram as scikit-image builds it for thresholding: integer data get one bin per integer
/// value between min and max (`_bincount_histogram`), float data `nbins` equal bins over
/// [min, max] (`np.histogram`). Returns (counts, bin centres).
pub fn histogram<T: Grey>(data: &[T], nbins: usize) -> Result<(Vec<u64>, Vec<f64>)> {
    let (counts, bins) = histogram_binned(data, nbins)?;
    Ok((counts, bins.centres()))
}

/// [`histogram`] with its [`Binning`] (for further histograms on the same bins).
pub fn histogram_binned<T: Grey>(data: &[T], nbins: usize) -> Result<(Vec<u64>, Binning)> {
    if data.is_empty() {
        return Err(SegmentError::Empty([0, 0, 0]));
    }
    check_finite(data)?;
    let (lo, hi) = min_max(data);
    let (lo, hi) = (lo.to_f64(), hi.to_f64());
    if lo == hi {
        return Err(SegmentError::Constant(lo));
    }
    let bins = Binning::with_bins(lo, hi, T::INTEGER, nbins);
    let nb = bins.len();
    let counts = data
        .par_chunks(1 << 18)
        .fold(
            || vec![0u64; nb],
            |mut h, c| {
                for &v in c {
                    h[bins.index(v.to_f64())] += 1;
                }
                h
            },
        )
        .reduce(
            || vec![0u64; nb],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    Ok((counts, bins))
}

/// Otsu's threshold (Otsu 1979): the bin centre that maximises the between-class variance,
/// computed exactly as `skimage.filters.threshold_otsu` (per-integer bins for integer data,
/// 256 bins for floats, first maximum on ties). Solid is `value > threshold`.
pub fn threshold_otsu<T: Grey>(data: &[T]) -> Result<f64> {
    let (counts, centres) = histogram(data, if T::INTEGER { 0 } else { 256 })?;
    Ok(otsu_from_histogram(&counts, &centres))
}

/// Otsu on a given histogram (see [`threshold_otsu`]).
pub fn otsu_from_histogram(counts: &[u64], centres: &[f64]) -> f64 {
    let n = counts.len();
    let mut w1 = vec![0f64; n];
    let mut m1 = vec![0f64; n];
    let (mut cw, mut cm) = (0.0, 0.0);
    for i in 0..n {
        cw += counts[i] as f64;
        cm += counts[i] as f64 * centres[i];
        w1[i] = cw;
        m1[i] = if cw > 0.0 { cm / cw } else { 0.0 };
    }
    let mut w2 = vec![0f64; n];
    let mut m2 = vec![0f64; n];
    let (mut cw, mut cm) = (0.0, 0.0);
    for i in (0..n).rev() {
        cw += counts[i] as f64;
        cm += counts[i] as f64 * centres[i];
        w2[i] = cw;
        m2[i] = if cw > 0.0 { cm / cw } else { 0.0 };
    }
    let mut best = (f64::NEG_INFINITY, 0usize);
    for i in 0..n - 1 {
        let v = w1[i] * w2[i + 1] * (m1[i] - m2[i + 1]).powi(2);
        if v > best.0 {
            best = (v, i);
        }
    }
    centres[best.1]
}

/// Otsu's split moved within the gap between its two classes, see [`threshold_otsu_level`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OtsuLevel {
    /// Otsu's threshold (as [`threshold_otsu`]).
    pub otsu: f64,
    /// Mean grey value of the class at or below Otsu's threshold (pore, for bright solid).
    pub mean_low: f64,
    /// Mean grey value of the class above Otsu's threshold.
    pub mean_high: f64,
    /// `mean_low + level * (mean_high - mean_low)`.
    pub threshold: f64,
}

/// Means of the histogram classes `centre <= t` and `centre > t`; `None` when one is empty.
pub fn class_means(counts: &[u64], centres: &[f64], t: f64) -> Option<(f64, f64)> {
    let (mut w0, mut s0, mut w1, mut s1) = (0f64, 0f64, 0f64, 0f64);
    for (&c, &x) in counts.iter().zip(centres) {
        if x <= t {
            w0 += c as f64;
            s0 += c as f64 * x;
        } else {
            w1 += c as f64;
            s1 += c as f64 * x;
        }
    }
    (w0 > 0.0 && w1 > 0.0).then(|| (s0 / w0, s1 / w1))
}

/// Threshold at fraction `level` of the way from the mean of Otsu's lower class to the mean of
/// its upper class: `t = m0 + level (m1 - m0)`.
///
/// Why: Otsu's threshold is (up to histogram discretisation) the midpoint of its own two
/// class means — the fixed point of Ridler & Calvard's iterative selection (1978), which
/// maximises the same between-class variance — so `level = 0.5` is Otsu again, and `level`
/// is the "ISO-x %" surface determination of industrial CT metrology (the iso-value at x %
/// of the way from the background to the material grey level; ISO-50 is the unbiased edge of
/// a blurred straight step). A boundary convention that counts the partial-volume rim as
/// solid (as hand-traced grain outlines do) is a lower `level`; the class means stay those
/// of Otsu's split, so the rule needs no new statistics and is invariant to any linear grey
/// scaling. Solid is `value > threshold`.
pub fn threshold_otsu_level<T: Grey>(data: &[T], level: f64) -> Result<OtsuLevel> {
    if !(level.is_finite() && level > 0.0 && level < 1.0) {
        return Err(SegmentError::InvalidParameter {
            name: "iso level",
            reason: format!(
                "{level} must be strictly between 0 (the lower class mean) and 1 (the upper)"
            ),
        });
    }
    let (counts, centres) = histogram(data, if T::INTEGER { 0 } else { 256 })?;
    let otsu = otsu_from_histogram(&counts, &centres);
    // Otsu on a non-constant histogram always leaves both classes non-empty (its split lies
    // between the first and the last occupied bin), so this cannot fail.
    let (mean_low, mean_high) =
        class_means(&counts, &centres, otsu).ok_or_else(|| SegmentError::InvalidParameter {
            name: "iso level",
            reason: "Otsu's split left a class empty".into(),
        })?;
    Ok(OtsuLevel {
        otsu,
        mean_low,
        mean_high,
        threshold: mean_low + level * (mean_high - mean_low),
    })
}

/// Iso-level that puts the threshold on the surface of a blurred convex grain: the
/// coefficient `K` of `level = 0.5 - K * band / solid` ([`threshold_surface`]).
///
/// A Gaussian point spread of width sigma moves the 50 % iso-surface of a grain of mean
/// radius of curvature R inward: the blurred indicator of a ball at its own surface is
/// `1/2 - phi(0) sigma / R` (phi the standard normal density; the exact blurred-ball profile
/// at r = R, dropping terms in exp(-2 R^2 / sigma^2)). Both lengths are read off the
/// histogram: a blurred step puts `2 Phi^-1(3/4) sigma = 1.349 sigma` of grey ramp between
/// the 25 % and 75 % levels, so the voxels of that band number `1.349 sigma S` for an
/// interface of area S, and `R = 3 V / S` for grains of volume V (exact for balls). The area
/// cancels: `phi(0) sigma / R = phi(0) / (6 Phi^-1(3/4)) * band / V`.
pub const SURFACE_LEVEL_K: f64 = 0.398_942_280_401_432_7 / (6.0 * 0.674_489_750_196_081_7);

/// Lowest level [`threshold_surface`] computes: a band as large as the solid (sigma of the
/// order of R) means the blur model no longer describes the scan; the level stops there.
pub const SURFACE_LEVEL_MIN: f64 = 0.3;

/// The threshold of [`threshold_surface`] and every number it was chosen from (grey units
/// of the data it saw).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SurfaceLevel {
    /// Otsu's threshold, which splits the voxels into the two phases first.
    pub otsu: f64,
    /// Grey level of the pore: the median of the voxels whose whole 3x3x3 neighbourhood is
    /// on the pore side of Otsu's threshold (the mean of Otsu's pore class where none is).
    pub pore_level: f64,
    /// Grey level of the solid, the same way.
    pub solid_level: f64,
    /// Voxels with grey between the 25 % and 75 % levels of pore -> solid, per voxel of
    /// Otsu's solid class.
    pub band_fraction: f64,
    /// Fraction of the way from `pore_level` to `solid_level` the threshold sits at.
    pub level: f64,
    /// True when `level` was given (`--iso-level`), false when computed from the band.
    pub level_given: bool,
    /// True when a phase had no interior voxel and its level is Otsu's class mean.
    pub levels_from_class_means: bool,
    /// `pore_level + level * (solid_level - pore_level)`.
    pub threshold: f64,
}

impl SurfaceLevel {
    /// The grey values mapped back from a 0..1 normalisation of the window `(lo, hi)`.
    pub fn to_input_units(&mut self, (lo, hi): (f64, f64)) {
        let m = |v: f64| lo + v * (hi - lo);
        self.otsu = m(self.otsu);
        self.pore_level = m(self.pore_level);
        self.solid_level = m(self.solid_level);
        self.threshold = m(self.threshold);
    }
}

/// The bins of the threshold histograms ([`histogram`], the chunked pass, the surface
/// threshold's interior histograms): one per integer value between the minimum and the
/// maximum for integer data when asked for (`nbins = 0`) and fewer than 2^20, else `nbins`
/// (at least 2) equal bins over [min, max].
#[derive(Clone, Copy, Debug)]
pub struct Binning {
    lo: f64,
    hi: f64,
    per_int: bool,
    n: usize,
}

impl Binning {
    /// The bins Otsu's threshold uses for data with minimum `lo` and maximum `hi` (`lo < hi`):
    /// per integer for integer data, 256 for floats.
    pub fn new(lo: f64, hi: f64, integer: bool) -> Self {
        Self::with_bins(lo, hi, integer, if integer { 0 } else { 256 })
    }
    /// As [`histogram`] with `nbins`.
    pub fn with_bins(lo: f64, hi: f64, integer: bool, nbins: usize) -> Self {
        let per_int = integer && (hi - lo) < (1 << 20) as f64 && nbins == 0;
        let n = if per_int {
            (hi - lo) as usize + 1
        } else {
            nbins.max(2)
        };
        Binning { lo, hi, per_int, n }
    }
    /// One bin per integer value.
    pub fn per_integer(&self) -> bool {
        self.per_int
    }
    /// Number of bins.
    pub fn len(&self) -> usize {
        self.n
    }
    /// Always false (at least two bins).
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Bin of value `v` (clamped to the range).
    #[inline]
    pub fn index(&self, v: f64) -> usize {
        if self.per_int {
            ((v - self.lo) as usize).min(self.n - 1)
        } else {
            (((v - self.lo) / (self.hi - self.lo) * self.n as f64) as usize).min(self.n - 1)
        }
    }
    /// Bin centres.
    pub fn centres(&self) -> Vec<f64> {
        let w = (self.hi - self.lo) / self.n as f64;
        (0..self.n)
            .map(|i| {
                if self.per_int {
                    self.lo + i as f64
                } else {
                    self.lo + (i as f64 + 0.5) * w
                }
            })
            .collect()
    }
}

/// Adds to `low` / `high` the voxels of the box `[lo, hi)` of `data` (a box of shape `shape`)
/// whose 3x3x3 neighbourhood, as far as it lies inside `data`, is wholly at or below
/// (`low`) or wholly above (`high`) `t`. Pass a box with a one-voxel ring around `[lo, hi)`
/// wherever that ring exists in the volume, so that a chunk counts what the whole volume
/// would.
///
/// The neighbourhood test is an erosion by the 3x3x3 cube, which for cubic voxels is exactly
/// "no voxel of the other phase within a Euclidean distance below 2": the voxels it keeps
/// are out of reach of the partial-volume rim of a sharp edge.
#[allow(clippy::too_many_arguments)]
pub fn count_interior<T: Grey>(
    data: &[T],
    shape: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    t: f64,
    bins: &Binning,
    low: &mut [u64],
    high: &mut [u64],
) {
    let [_, ny, nx] = shape;
    let mut side: Vec<u8> = data.par_iter().map(|v| u8::from(v.to_f64() > t)).collect();
    // Minimum (all solid) and maximum (any solid) of the side over the 3x3x3 neighbourhood,
    // separably, three bytes per voxel in all: mn ends in t1, mx in t2.
    let mut t1 = vec![0u8; side.len()];
    let mut t2 = vec![0u8; side.len()];
    let min3 = |a: u8, b: u8, c: u8| a.min(b).min(c);
    let max3 = |a: u8, b: u8, c: u8| a.max(b).max(c);
    neighbourhood_pass(&side, &mut t1, shape, 2, min3);
    neighbourhood_pass(&t1, &mut t2, shape, 1, min3);
    neighbourhood_pass(&t2, &mut t1, shape, 0, min3);
    neighbourhood_pass(&side, &mut t2, shape, 2, max3);
    neighbourhood_pass(&t2, &mut side, shape, 1, max3);
    neighbourhood_pass(&side, &mut t2, shape, 0, max3);
    let (mn, mx) = (t1, t2);
    let nb = bins.len();
    let (l, h) = (lo[0]..hi[0])
        .into_par_iter()
        .fold(
            || (vec![0u64; nb], vec![0u64; nb]),
            |(mut l, mut h), z| {
                for y in lo[1]..hi[1] {
                    let row = (z * ny + y) * nx;
                    for i in row + lo[2]..row + hi[2] {
                        if mx[i] == 0 {
                            l[bins.index(data[i].to_f64())] += 1;
                        } else if mn[i] == 1 {
                            h[bins.index(data[i].to_f64())] += 1;
                        }
                    }
                }
                (l, h)
            },
        )
        .reduce(
            || (vec![0u64; nb], vec![0u64; nb]),
            |(mut a, mut b), (c, d)| {
                a.iter_mut().zip(c).for_each(|(x, y)| *x += y);
                b.iter_mut().zip(d).for_each(|(x, y)| *x += y);
                (a, b)
            },
        );
    low.iter_mut().zip(l).for_each(|(x, y)| *x += y);
    high.iter_mut().zip(h).for_each(|(x, y)| *x += y);
}

/// `dst = op(src[-1], src[0], src[+1])` along `axis` of a C-order volume (neighbours outside
/// the volume left out), row by row so that the compiler vectorises it.
fn neighbourhood_pass(
    src: &[u8],
    dst: &mut [u8],
    [nz, ny, nx]: [usize; 3],
    axis: usize,
    op: impl Fn(u8, u8, u8) -> u8 + Sync,
) {
    let plane = ny * nx;
    match axis {
        2 => dst
            .par_chunks_mut(nx)
            .zip(src.par_chunks(nx))
            .for_each(|(d, s)| {
                if nx < 3 {
                    for x in 0..nx {
                        d[x] = op(s[x.saturating_sub(1)], s[x], s[(x + 1).min(nx - 1)]);
                    }
                    return;
                }
                d[0] = op(s[0], s[0], s[1]);
                d[nx - 1] = op(s[nx - 2], s[nx - 1], s[nx - 1]);
                for (o, w) in d[1..nx - 1].iter_mut().zip(s.windows(3)) {
                    *o = op(w[0], w[1], w[2]);
                }
            }),
        1 => dst.par_chunks_mut(plane).enumerate().for_each(|(z, d)| {
            let s = &src[z * plane..(z + 1) * plane];
            for y in 0..ny {
                let (ym, yp) = (y.saturating_sub(1), (y + 1).min(ny - 1));
                let (a, b, c) = (&s[ym * nx..][..nx], &s[y * nx..][..nx], &s[yp * nx..][..nx]);
                for (((o, &a), &b), &c) in d[y * nx..][..nx].iter_mut().zip(a).zip(b).zip(c) {
                    *o = op(a, b, c);
                }
            }
        }),
        _ => dst.par_chunks_mut(plane).enumerate().for_each(|(z, d)| {
            let (zm, zp) = (z.saturating_sub(1), (z + 1).min(nz - 1));
            let (a, b, c) = (
                &src[zm * plane..][..plane],
                &src[z * plane..][..plane],
                &src[zp * plane..][..plane],
            );
            for (((o, &a), &b), &c) in d.iter_mut().zip(a).zip(b).zip(c) {
                *o = op(a, b, c);
            }
        }),
    }
}

/// Median of a histogram: the centre of the first bin where the cumulative count reaches
/// half the total; `None` for an empty histogram.
fn histogram_median(counts: &[u64], centres: &[f64]) -> Option<f64> {
    let total: u64 = counts.iter().sum();
    if total == 0 {
        return None;
    }
    let mut c = 0u64;
    for (&n, &x) in counts.iter().zip(centres) {
        c += n;
        if 2 * c >= total {
            return Some(x);
        }
    }
    centres.last().copied()
}

/// The surface threshold from the whole histogram (`counts` at `centres`), Otsu's threshold
/// on it, and the interior histograms of [`count_interior`] (same bins). `level`: a given
/// fraction instead of the computed one. `dark_solid`: the solid is the darker phase.
pub fn surface_level_from_counts(
    counts: &[u64],
    centres: &[f64],
    otsu: f64,
    interior_low: &[u64],
    interior_high: &[u64],
    dark_solid: bool,
    level: Option<f64>,
) -> Result<SurfaceLevel> {
    if let Some(f) = level {
        if !(f.is_finite() && f > 0.0 && f < 1.0) {
            return Err(SegmentError::InvalidParameter {
                name: "iso level",
                reason: format!(
                    "{f} must be strictly between 0 (the pore level) and 1 (the solid level)"
                ),
            });
        }
    }
    let (m0, m1) =
        class_means(counts, centres, otsu).ok_or_else(|| SegmentError::InvalidParameter {
            name: "threshold",
            reason: "Otsu's split left a class empty".into(),
        })?;
    let low = histogram_median(interior_low, centres);
    let high = histogram_median(interior_high, centres);
    let levels_from_class_means = low.is_none() || high.is_none();
    let (low, high) = (low.unwrap_or(m0), high.unwrap_or(m1));
    let (pore, solid) = if dark_solid { (high, low) } else { (low, high) };
    let (b0, b1) = {
        let a = pore + 0.25 * (solid - pore);
        let b = pore + 0.75 * (solid - pore);
        (a.min(b), a.max(b))
    };
    let (mut band, mut n_solid) = (0u64, 0u64);
    for (&n, &x) in counts.iter().zip(centres) {
        if x > b0 && x <= b1 {
            band += n;
        }
        if (x > otsu) != dark_solid {
            n_solid += n;
        }
    }
    let band_fraction = band as f64 / n_solid.max(1) as f64;
    let f = level.unwrap_or_else(|| (0.5 - SURFACE_LEVEL_K * band_fraction).max(SURFACE_LEVEL_MIN));
    Ok(SurfaceLevel {
        otsu,
        pore_level: pore,
        solid_level: solid,
        band_fraction,
        level: f,
        level_given: level.is_some(),
        levels_from_class_means,
        threshold: pore + f * (solid - pore),
    })
}

/// Threshold on the surface of the grains (the default of the classical pipeline): at the
/// fraction `level` of the way from the grey level of the pore to that of the solid, each
/// the median of its phase's interior (voxels at least 2 voxels from Otsu's boundary, free
/// of the partial-volume rim), with `level = 0.5 - SURFACE_LEVEL_K * band / solid` unless
/// given: the grey value a blurred convex grain has at its own surface
/// ([`SURFACE_LEVEL_K`]), from the width of the grey ramp and the grain size the histogram
/// shows. Solid is `value > threshold` (`value <= threshold` with `dark_solid`).
///
/// Why not Otsu: Otsu's threshold is the midpoint of its class means, and those are pulled
/// toward each other by the rim voxels in proportion to the interface per voxel of each
/// class; in a dense packing (a small pore class) that moves Otsu toward the solid and thins
/// every grain. Measured on 12 volumes of an independent phantom generator
/// (bench/segment/README-matrix.md): foreground accuracy at this threshold within 0.002 of
/// that of the best level chosen against the truth on 10 of them (0.006 and 0.012 below it on
/// the two blurriest), where Otsu's is 0.001-0.034 below it.
///
/// # Examples
///
/// Pore 100, solid 200, no blur: the phases' levels are exact and, with no ramp, the level is
/// 0.5.
///
/// ```
/// use grainbreak_segment::threshold::threshold_surface;
/// let shape = [8, 8, 16];
/// let grey: Vec<u8> = (0..8 * 8 * 16).map(|i| if i % 16 < 8 { 100 } else { 200 }).collect();
/// let s = threshold_surface(&grey, shape, false, None).unwrap();
/// assert_eq!((s.pore_level, s.solid_level, s.level), (100.0, 200.0, 0.5));
/// assert_eq!(s.threshold, 150.0);
/// ```
pub fn threshold_surface<T: Grey>(
    data: &[T],
    shape: [usize; 3],
    dark_solid: bool,
    level: Option<f64>,
) -> Result<SurfaceLevel> {
    crate::grid::check_shape(data.len(), shape)?;
    let (counts, bins) = histogram_binned(data, if T::INTEGER { 0 } else { 256 })?;
    let centres = bins.centres();
    let otsu = otsu_from_histogram(&counts, &centres);
    let mut low = vec![0u64; bins.len()];
    let mut high = vec![0u64; bins.len()];
    count_interior(data, shape, [0; 3], shape, otsu, &bins, &mut low, &mut high);
    surface_level_from_counts(&counts, &centres, otsu, &low, &high, dark_solid, level)
}

/// Multi-level Otsu (Liao, Chen & Chung 2001): the `classes - 1` thresholds that maximise the
/// between-class variance, found exactly by dynamic programming over a `nbins` histogram
/// (256 as scikit-image's `threshold_multiotsu`; integer data with fewer distinct values use
/// one bin per value). Thresholds are bin centres, ascending; a voxel is in class k when it
/// exceeds exactly k thresholds. Use for three-phase scans (pore / binder or water / grain).
pub fn threshold_multiotsu<T: Grey>(data: &[T], classes: usize, nbins: usize) -> Result<Vec<f64>> {
    if !(2..=16).contains(&classes) {
        return Err(SegmentError::InvalidParameter {
            name: "classes",
            reason: format!("{classes} must be in 2..=16"),
        });
    }
    let (lo, hi) = {
        check_finite(data)?;
        let (a, b) = min_max(data);
        (a.to_f64(), b.to_f64())
    };
    let use_int = T::INTEGER && hi - lo + 1.0 <= nbins as f64;
    let (counts, centres) = histogram(data, if use_int { 0 } else { nbins })?;
    let nb = counts.len();
    if nb < classes {
        return Err(SegmentError::InvalidParameter {
            name: "classes",
            reason: format!("{classes} classes need at least as many grey levels; data has {nb}"),
        });
    }
    let mut pw = vec![0f64; nb + 1];
    let mut pm = vec![0f64; nb + 1];
    for i in 0..nb {
        pw[i + 1] = pw[i] + counts[i] as f64;
        pm[i + 1] = pm[i] + counts[i] as f64 * centres[i];
    }
    // Score of a class covering bins [a, b): (sum of values)^2 / weight.
    let cost = |a: usize, b: usize| {
        let w = pw[b] - pw[a];
        if w > 0.0 {
            let m = pm[b] - pm[a];
            m * m / w
        } else {
            0.0
        }
    };
    // dp[k][b]: best score of k+1 classes over bins [0, b); arg[k][b]: start of the last class.
    let mut dp = vec![vec![f64::NEG_INFINITY; nb + 1]; classes];
    let mut arg = vec![vec![0usize; nb + 1]; classes];
    for b in 1..=nb {
        dp[0][b] = cost(0, b);
    }
    for k in 1..classes {
        for b in (k + 1)..=nb {
            for a in k..b {
                let v = dp[k - 1][a] + cost(a, b);
                if v > dp[k][b] {
                    dp[k][b] = v;
                    arg[k][b] = a;
                }
            }
        }
    }
    let mut cuts = Vec::with_capacity(classes - 1);
    let mut b = nb;
    for k in (1..classes).rev() {
        let a = arg[k][b];
        cuts.push(centres[a - 1]);
        b = a;
    }
    cuts.reverse();
    Ok(cuts)
}

/// `value > threshold` for every voxel.
pub fn binarize<T: Grey>(data: &[T], threshold: f64) -> Vec<bool> {
    data.par_iter().map(|v| v.to_f64() > threshold).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_of_two_clusters_splits_them() {
        // skimage.filters.threshold_otsu(np.array([10]*50 + [11]*10 + [200]*40, np.uint8)) == 11
        let mut d = vec![10u8; 50];
        d.extend([11u8; 10]);
        d.extend([200u8; 40]);
        assert_eq!(threshold_otsu(&d).unwrap(), 11.0);
        // Symmetric bimodal float data: threshold near the middle bin.
        let f: Vec<f32> = (0..1000)
            .map(|i| if i % 2 == 0 { 0.0 } else { 1.0 })
            .collect();
        let t = threshold_otsu(&f).unwrap();
        assert!((0.0..1.0).contains(&t), "{t}");
        assert!(binarize(&f, t).iter().filter(|&&b| b).count() == 500);
    }

    #[test]
    fn otsu_matches_brute_force_between_class_variance() {
        let d: Vec<u16> = (0..2000u32)
            .map(|i| ((i * i * 7 + 13 * i) % 997) as u16 / 3 + if i % 3 == 0 { 200 } else { 0 })
            .collect();
        let t = threshold_otsu(&d).unwrap();
        let var_at = |t: f64| {
            let (a, b): (Vec<f64>, Vec<f64>) = (
                d.iter().map(|&v| v as f64).filter(|&v| v <= t).collect(),
                d.iter().map(|&v| v as f64).filter(|&v| v > t).collect(),
            );
            if a.is_empty() || b.is_empty() {
                return 0.0;
            }
            let ma = a.iter().sum::<f64>() / a.len() as f64;
            let mb = b.iter().sum::<f64>() / b.len() as f64;
            a.len() as f64 * b.len() as f64 * (ma - mb).powi(2)
        };
        let best = (0..600).map(|t| var_at(t as f64)).fold(0.0, f64::max);
        assert!((var_at(t) - best).abs() <= 1e-9 * best);
    }

    #[test]
    fn otsu_level_moves_within_the_class_gap() {
        // Two pure phases, 10 (x50) and 200 (x40): Otsu's classes are exactly the two phases,
        // so the level-f threshold is 10 + f * 190.
        let mut d = vec![10u8; 50];
        d.extend([200u8; 40]);
        for (f, want) in [(0.25, 57.5), (0.5, 105.0), (0.9, 181.0)] {
            let o = threshold_otsu_level(&d, f).unwrap();
            assert_eq!((o.mean_low, o.mean_high), (10.0, 200.0));
            assert!((o.threshold - want).abs() < 1e-12, "{f}: {o:?}");
            assert_eq!(o.otsu, threshold_otsu(&d).unwrap());
        }
        // Two overlapping triangular clusters centred on 60 and 120 (half-width 40), symmetric
        // about 90: Otsu is the Ridler-Calvard fixed point, so level 0.5 (the midpoint of its
        // class means) lands within a grey level of Otsu and of the centre of symmetry.
        let mut d = Vec::new();
        for c in [60i32, 120] {
            for k in -40i32..=40 {
                d.extend(std::iter::repeat_n((c + k) as u8, (41 - k.abs()) as usize));
            }
        }
        let o = threshold_otsu_level(&d, 0.5).unwrap();
        assert!((o.threshold - o.otsu).abs() <= 1.0, "{o:?}");
        assert!((o.threshold - 90.0).abs() <= 1.0, "{o:?}");
        // Any level is the same affine rule on the same class means.
        let o3 = threshold_otsu_level(&d, 0.3).unwrap();
        let want = o.mean_low + 0.3 * (o.mean_high - o.mean_low);
        assert!((o3.threshold - want).abs() < 1e-12);
        // Levels outside (0, 1) and constant data are errors.
        for bad in [0.0, 1.0, -0.2, f64::NAN] {
            assert!(matches!(
                threshold_otsu_level(&d, bad),
                Err(SegmentError::InvalidParameter { .. })
            ));
        }
        assert!(matches!(
            threshold_otsu_level(&[5u8; 10], 0.3),
            Err(SegmentError::Constant(_))
        ));
    }

    /// The analytic profile of a ball of radius `r0` blurred by a Gaussian of sigma `s`, at
    /// distance `r` from its centre.
    fn blurred_ball(r: f64, r0: f64, s: f64) -> f64 {
        let erf = |x: f64| libm_erf(x);
        let g = |x: f64| (-x * x / (2.0 * s * s)).exp();
        let radial = 0.5 * (erf((r0 - r) / (2f64.sqrt() * s)) + erf((r0 + r) / (2f64.sqrt() * s)));
        if r < 1e-9 {
            return radial - (2.0 / std::f64::consts::PI).sqrt() * r0 / s * g(r0);
        }
        radial - s / r / (2.0 * std::f64::consts::PI).sqrt() * (g(r0 - r) - g(r0 + r))
    }

    /// erf by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), enough for a test profile.
    fn libm_erf(x: f64) -> f64 {
        let t = 1.0 / (1.0 + 0.3275911 * x.abs());
        let y = 1.0
            - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
                + 0.254829592)
                * t
                * (-x * x).exp();
        y.copysign(x)
    }

    #[test]
    fn surface_threshold_finds_the_surface_of_blurred_balls() {
        // Eight balls of radius 9 voxels blurred by sigma 1.5 voxels, pore 100, solid 200.
        // The blurred grey at the balls' own surface is 100 + 100 (1/2 - 0.399 * 1.5 / 9) =
        // 143.4 (the exact profile: `blurred_ball(9, 9, 1.5)`), where Otsu sits near the
        // midpoint of its class means; the surface threshold must recover the surface grey and
        // with it the balls' volume 8 * 4/3 pi 9^3.
        let (r0, s) = (9.0, 1.5);
        let n = 48usize;
        let shape = [n, n, n];
        let centres: Vec<[f64; 3]> = (0..8)
            .map(|k| {
                let c = |b: usize| 12.0 + 24.0 * b as f64;
                [c(k & 1), c((k >> 1) & 1), c(k >> 2)]
            })
            .collect();
        let grey: Vec<f32> = (0..n * n * n)
            .map(|i| {
                let p = [(i / (n * n)) as f64, ((i / n) % n) as f64, (i % n) as f64];
                let v: f64 = centres
                    .iter()
                    .map(|c| {
                        let r =
                            ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2))
                                .sqrt();
                        blurred_ball(r, r0, s)
                    })
                    .sum();
                (100.0 + 100.0 * v) as f32
            })
            .collect();
        let want = 100.0 + 100.0 * blurred_ball(r0, r0, s);
        assert!((want - 143.4).abs() < 0.6, "analytic surface grey {want}");
        let sl = threshold_surface(&grey, shape, false, None).unwrap();
        assert!((sl.pore_level - 100.0).abs() < 0.5, "{sl:?}");
        // The interior of a ball of 9 voxels under this blur stays a few grey levels below the
        // pure solid (its median voxel is 6 voxels deep, where the profile is 0.98).
        assert!((sl.solid_level - 200.0).abs() < 4.0, "{sl:?}");
        assert!(!sl.level_given && !sl.levels_from_class_means);
        assert!((sl.threshold - want).abs() < 1.5, "{sl:?} vs {want}");
        let vol = 8.0 * 4.0 / 3.0 * std::f64::consts::PI * r0.powi(3);
        let count = |t: f64| grey.iter().filter(|&&v| v as f64 > t).count() as f64;
        let err = (count(sl.threshold) / vol - 1.0).abs();
        assert!(err < 0.02, "volume error {err}, {sl:?}");
        // The 50 % level of the same phases (what a curvature-blind iso-surface takes) thins
        // every ball: more than twice the error.
        let mid = sl.pore_level + 0.5 * (sl.solid_level - sl.pore_level);
        let err_mid = (count(mid) / vol - 1.0).abs();
        assert!(err_mid > 2.0 * err && err_mid > 0.03, "{err_mid} vs {err}");
        // A given level is the same affine rule between the same phase levels.
        let g = threshold_surface(&grey, shape, false, Some(0.3)).unwrap();
        assert!(g.level_given && g.level == 0.3);
        assert!((g.threshold - (g.pore_level + 0.3 * (g.solid_level - g.pore_level))).abs() < 1e-9);
        // Inverted contrast with dark_solid: the same levels, mirrored.
        let inv: Vec<f32> = grey.iter().map(|&v| 300.0 - v).collect();
        let d = threshold_surface(&inv, shape, true, None).unwrap();
        assert!(
            (d.pore_level - (300.0 - sl.pore_level)).abs() < 1.0,
            "{d:?}"
        );
        assert!(
            (d.solid_level - (300.0 - sl.solid_level)).abs() < 1.0,
            "{d:?}"
        );
        assert!((d.level - sl.level).abs() < 0.01, "{d:?} vs {sl:?}");
        // Bad levels are errors.
        for bad in [0.0, 1.0, f64::NAN] {
            assert!(threshold_surface(&grey, shape, false, Some(bad)).is_err());
        }
    }

    #[test]
    fn surface_threshold_without_interior_falls_back_to_class_means() {
        // Alternating single-voxel planes: no voxel has a 3x3x3 neighbourhood on one side.
        let shape = [4, 4, 8];
        let grey: Vec<u8> = (0..128).map(|i| if i % 2 == 0 { 10 } else { 90 }).collect();
        let sl = threshold_surface(&grey, shape, false, None).unwrap();
        assert!(sl.levels_from_class_means, "{sl:?}");
        assert_eq!((sl.pore_level, sl.solid_level), (10.0, 90.0));
        assert!(sl.threshold > 10.0 && sl.threshold < 90.0);
    }

    #[test]
    fn surface_threshold_on_thin_and_tiny_volumes() {
        // Every axis of length 1, 2 and 3 (the neighbourhood passes' edge cases): a threshold
        // inside the data range, and the same numbers as a brute-force 3x3x3 test.
        for shape in [
            [1, 1, 2],
            [1, 2, 1],
            [2, 1, 1],
            [1, 1, 3],
            [3, 1, 1],
            [2, 3, 5],
            [3, 3, 3],
        ] {
            let n = shape.iter().product::<usize>();
            let grey: Vec<u16> = (0..n).map(|i| ((i * 7919 + 13) % 97) as u16 * 10).collect();
            let sl = threshold_surface(&grey, shape, false, None).unwrap();
            let (lo, hi) = min_max(&grey);
            assert!(
                sl.threshold >= lo as f64 && sl.threshold <= hi as f64,
                "{shape:?} {sl:?}"
            );
            let bins = Binning::new(lo as f64, hi as f64, true);
            let (mut l, mut h) = (vec![0u64; bins.len()], vec![0u64; bins.len()]);
            count_interior(&grey, shape, [0; 3], shape, sl.otsu, &bins, &mut l, &mut h);
            let (mut bl, mut bh) = (vec![0u64; bins.len()], vec![0u64; bins.len()]);
            let [nz, ny, nx] = shape;
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        let v = grey[(z * ny + y) * nx + x] as f64;
                        let side = v > sl.otsu;
                        let mut same = true;
                        for dz in -1i64..=1 {
                            for dy in -1i64..=1 {
                                for dx in -1i64..=1 {
                                    let (a, b, c) = (z as i64 + dz, y as i64 + dy, x as i64 + dx);
                                    if a < 0
                                        || b < 0
                                        || c < 0
                                        || a >= nz as i64
                                        || b >= ny as i64
                                        || c >= nx as i64
                                    {
                                        continue;
                                    }
                                    let w = grey[((a as usize) * ny + b as usize) * nx + c as usize]
                                        as f64;
                                    same &= (w > sl.otsu) == side;
                                }
                            }
                        }
                        if same {
                            if side {
                                bh[bins.index(v)] += 1
                            } else {
                                bl[bins.index(v)] += 1
                            }
                        }
                    }
                }
            }
            assert_eq!((l, h), (bl, bh), "{shape:?}");
        }
    }

    #[test]
    fn multiotsu_finds_three_phases() {
        let mut d = vec![20u8; 300];
        d.extend(vec![100u8; 300]);
        d.extend(vec![220u8; 300]);
        d.extend((0..90).map(|i| (i % 30 + 5) as u8));
        let t = threshold_multiotsu(&d, 3, 256).unwrap();
        assert_eq!(t.len(), 2);
        assert!(t[0] >= 34.0 && t[0] < 100.0, "{t:?}");
        assert!(t[1] >= 100.0 && t[1] < 220.0, "{t:?}");
        // With 2 classes it is Otsu.
        let t2 = threshold_multiotsu(&d, 2, 256).unwrap();
        assert_eq!(t2[0], threshold_otsu(&d).unwrap());
    }

    #[test]
    fn constant_volume_is_an_error() {
        assert!(matches!(
            threshold_otsu(&[3u16; 100]),
            Err(SegmentError::Constant(_))
        ));
    }
}
