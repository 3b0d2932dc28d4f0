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
    use rayon::prelude::*;
    if let Some(i) = data.par_iter().position_first(|v| !v.to_f64().is_finite()) {
        return Err(crate::SegmentError::NonFinite {
            index: i,
            value: data[i].to_f64(),
        });
    }
    Ok(())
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
