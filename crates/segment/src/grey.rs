//! The grey-value types the filters accept (u8, u16, f32 scans; u32 for completeness).

/// A scalar grey value. Integer types get exact per-integer histograms (Otsu, percentiles);
/// f32 gets 256-bin histograms over its range, as scikit-image does.
pub trait Grey: Copy + Send + Sync + PartialOrd + Default + 'static {
    /// True for integer types.
    const INTEGER: bool;
    /// Value as f64.
    fn to_f64(self) -> f64;
    /// Nearest representable value (rounded and clamped for integers).
    fn from_f64(v: f64) -> Self;
    /// Minimum (branch-free where the type allows).
    fn min_g(a: Self, b: Self) -> Self;
    /// Maximum.
    fn max_g(a: Self, b: Self) -> Self;
}

macro_rules! int_grey {
    ($t:ty) => {
        impl Grey for $t {
            const INTEGER: bool = true;
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn from_f64(v: f64) -> Self {
                v.round().clamp(<$t>::MIN as f64, <$t>::MAX as f64) as $t
            }
            #[inline]
            fn min_g(a: Self, b: Self) -> Self {
                a.min(b)
            }
            #[inline]
            fn max_g(a: Self, b: Self) -> Self {
                a.max(b)
            }
        }
    };
}
int_grey!(u8);
int_grey!(u16);
int_grey!(u32);

impl Grey for f32 {
    const INTEGER: bool = false;
    #[inline]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline]
    fn min_g(a: Self, b: Self) -> Self {
        a.min(b)
    }
    #[inline]
    fn max_g(a: Self, b: Self) -> Self {
        a.max(b)
    }
}

/// Fails on the first NaN or infinity (only possible for f32 data).
pub fn check_finite<T: Grey>(data: &[T]) -> crate::Result<()> {
    if T::INTEGER {
        return Ok(());
    }
    if let Some(i) = first_where(data, |v| !v.to_f64().is_finite()) {
        return Err(crate::SegmentError::NonFinite {
            index: i,
            value: data[i].to_f64(),
        });
    }
    Ok(())
}

/// Index of the first element satisfying `bad`, searched in parallel over chunks of 64 Ki
/// elements. Rayon's per-element `position_first` costs ~15 ns an element in its splitting
/// bookkeeping (36 ms on a 2.4 M-voxel distance map, more than the test itself); a chunk is
/// scanned with a plain loop.
pub(crate) fn first_where<T: Sync>(data: &[T], bad: impl Fn(&T) -> bool + Sync) -> Option<usize> {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 16;
    data.par_chunks(CHUNK)
        .enumerate()
        .find_first(|(_, c)| c.iter().any(&bad))
        .map(|(k, c)| k * CHUNK + c.iter().position(&bad).expect("the chunk holds a match"))
}

/// (min, max) of the data.
pub fn min_max<T: Grey>(data: &[T]) -> (T, T) {
    use rayon::prelude::*;
    data.par_chunks(1 << 16)
        .map(|c| {
            c.iter().fold((c[0], c[0]), |(lo, hi), &v| {
                (T::min_g(lo, v), T::max_g(hi, v))
            })
        })
        .reduce_with(|a, b| (T::min_g(a.0, b.0), T::max_g(a.1, b.1)))
        .unwrap_or((T::default(), T::default()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_where_finds_the_first_match_across_chunks() {
        // Three and a half chunks; matches in the second and fourth chunk: the first one wins
        // whatever the thread that scans it.
        let n = (7 << 16) / 2;
        let mut v = vec![0.0f32; n];
        v[(1 << 16) + 5] = f32::NAN;
        v[(3 << 16) + 1] = f32::INFINITY;
        v[(1 << 16) + 9] = f32::NAN;
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let got = pool.install(|| first_where(&v, |x| !x.is_finite()));
            assert_eq!(got, Some((1 << 16) + 5), "{threads} threads");
        }
        assert_eq!(first_where(&v[..1 << 16], |x| !x.is_finite()), None);
        assert_eq!(first_where::<f32>(&[], |x| !x.is_finite()), None);
        let e = check_finite(&v).unwrap_err();
        assert!(
            matches!(e, crate::SegmentError::NonFinite { index, .. } if index == (1 << 16) + 5)
        );
    }
}
