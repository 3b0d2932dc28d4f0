//! Intensity normalisation to a percentile window.

use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, min_max, Grey};
use rayon::prelude::*;

/// The `q`-th percentile (0..=100) with numpy's default linear interpolation between the two
/// nearest order statistics (`np.percentile(data, q)`). Exact for every type: integer data use
/// a full histogram, f32 data a 65536-bin histogram that locates the bracketing bin, then an
/// exact selection inside it, so no copy of the volume is made.
pub fn percentile<T: Grey>(data: &[T], q: f64) -> Result<f64> {
    if data.is_empty() {
        return Err(SegmentError::Empty([0, 0, 0]));
    }
    if !(0.0..=100.0).contains(&q) {
        return Err(SegmentError::InvalidParameter {
            name: "percentile",
            reason: format!("{q} is not in 0..=100"),
        });
    }
    check_finite(data)?;
    let n = data.len();
    let pos = q / 100.0 * (n - 1) as f64;
    let k0 = pos.floor() as usize;
    let k1 = (k0 + 1).min(n - 1);
    let frac = pos - k0 as f64;
    let (a, b) = order_stats(data, k0, k1);
    Ok(a + frac * (b - a))
}

/// The k0-th and k1-th smallest values (0-based, k0 <= k1).
fn order_stats<T: Grey>(data: &[T], k0: usize, k1: usize) -> (f64, f64) {
    let (lo, hi) = min_max(data);
    let (lo, hi) = (lo.to_f64(), hi.to_f64());
    if lo == hi {
        return (lo, lo);
    }
    const NB: usize = 65536;
    let bin_of = |v: f64| -> usize {
        if T::INTEGER && hi - lo < NB as f64 {
            (v - lo) as usize
        } else {
            (((v - lo) / (hi - lo)) * NB as f64).min(NB as f64 - 1.0) as usize
        }
    };
    let hist = data
        .par_chunks(1 << 18)
        .fold(
            || vec![0u64; NB],
            |mut h, c| {
                for &v in c {
                    h[bin_of(v.to_f64())] += 1;
                }
                h
            },
        )
        .reduce(
            || vec![0u64; NB],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    let select = |k: usize| -> f64 {
        let mut cum = 0u64;
        for (bin, &c) in hist.iter().enumerate() {
            if cum + c > k as u64 {
                let within = (k as u64 - cum) as usize;
                if T::INTEGER && hi - lo < NB as f64 {
                    return lo + bin as f64;
                }
                let mut vals: Vec<f64> = data
                    .par_iter()
                    .map(|v| v.to_f64())
                    .filter(|&v| bin_of(v) == bin)
                    .collect();
                vals.select_nth_unstable_by(within, |a, b| a.partial_cmp(b).unwrap());
                return vals[within];
            }
            cum += c;
        }
        hi
    };
    (select(k0), select(k1))
}

/// Maps grey values linearly so that the `p_lo` and `p_hi` percentiles become 0 and 1,
/// clipping outside (the usual CT windowing: a few bright inclusions or ring artefacts
/// cannot stretch the scale). Returns the f32 volume and the window `(lo, hi)` in input units.
/// Otsu on the result equals Otsu on the input up to the clipping, so this step matters for
/// the grey-value filters and for SAM, not for the threshold.
pub fn normalize_percentile<T: Grey>(
    data: &[T],
    p_lo: f64,
    p_hi: f64,
) -> Result<(Vec<f32>, (f64, f64))> {
    if !(p_lo < p_hi) {
        return Err(SegmentError::InvalidParameter {
            name: "percentile window",
            reason: format!("low {p_lo} must be < high {p_hi}"),
        });
    }
    let lo = percentile(data, p_lo)?;
    let hi = percentile(data, p_hi)?;
    if hi <= lo {
        return Err(SegmentError::Constant(lo));
    }
    let s = 1.0 / (hi - lo);
    let out = data
        .par_iter()
        .map(|v| (((v.to_f64() - lo) * s).clamp(0.0, 1.0)) as f32)
        .collect();
    Ok((out, (lo, hi)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_match_numpy_linear() {
        // np.percentile(np.arange(10), [0, 25, 50, 99]) = [0, 2.25, 4.5, 8.91]
        let d: Vec<u16> = (0..10).collect();
        for (q, want) in [(0.0, 0.0), (25.0, 2.25), (50.0, 4.5), (99.0, 8.91)] {
            assert!((percentile(&d, q).unwrap() - want).abs() < 1e-12, "q {q}");
        }
        let f: Vec<f32> = (0..10).rev().map(|v| v as f32 * 0.5).collect();
        assert!((percentile(&f, 25.0).unwrap() - 1.125).abs() < 1e-6);
    }

    #[test]
    fn window_clips_and_scales() {
        let d: Vec<u8> = (0..=100).collect();
        let (out, (lo, hi)) = normalize_percentile(&d, 10.0, 90.0).unwrap();
        assert_eq!((lo, hi), (10.0, 90.0));
        assert_eq!(out[0], 0.0);
        assert_eq!(out[100], 1.0);
        assert!((out[50] - 0.5).abs() < 1e-6);
    }

    #[test]
    fn constant_and_nan_are_errors() {
        assert!(matches!(
            normalize_percentile(&[5u16; 10], 1.0, 99.0),
            Err(SegmentError::Constant(_))
        ));
        assert!(matches!(
            percentile(&[1.0f32, f32::NAN], 50.0),
            Err(SegmentError::NonFinite { .. })
        ));
    }
}
