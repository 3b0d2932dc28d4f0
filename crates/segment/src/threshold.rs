//! Global thresholds: Otsu, multi-level Otsu, and the binarisation helper.

use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, min_max, Grey};
use rayon::prelude::*;

/// Histogram as scikit-image builds it for thresholding: integer data get one bin per integer
/// value between min and max (`_bincount_histogram`), float data `nbins` equal bins over
/// [min, max] (`np.histogram`). Returns (counts, bin centres).
pub fn histogram<T: Grey>(data: &[T], nbins: usize) -> Result<(Vec<u64>, Vec<f64>)> {
    if data.is_empty() {
        return Err(SegmentError::Empty([0, 0, 0]));
    }
    check_finite(data)?;
    let (lo, hi) = min_max(data);
    let (lo, hi) = (lo.to_f64(), hi.to_f64());
    if lo == hi {
        return Err(SegmentError::Constant(lo));
    }
    let per_int = T::INTEGER && (hi - lo) < (1 << 20) as f64 && nbins == 0;
    let nb = if per_int {
        (hi - lo) as usize + 1
    } else {
        nbins.max(2)
    };
    let width = (hi - lo) / nb as f64;
    let bin = |v: f64| -> usize {
        if per_int {
            (v - lo) as usize
        } else {
            (((v - lo) / (hi - lo) * nb as f64) as usize).min(nb - 1)
        }
    };
    let counts = data
        .par_chunks(1 << 18)
        .fold(
            || vec![0u64; nb],
            |mut h, c| {
                for &v in c {
                    h[bin(v.to_f64())] += 1;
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
    let centres = (0..nb)
        .map(|i| {
            if per_int {
                lo + i as f64
            } else {
                lo + (i as f64 + 0.5) * width
            }
        })
        .collect();
    Ok((counts, centres))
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
