//! Element-wise and matrix kernels of the CPU paths (decoder, TinyViT, ViT): the GEMM
//! wrapper, horizontal sums and maxima in 8 lanes, the softmax pieces, GELU and a
//! vectorisable `exp`, and the `dispatch!` macro that compiles a kernel a second time with
//! AVX2 enabled. Every kernel gives bit-identical results on both paths (no FMA
//! contraction), so the dispatch only changes speed.

use gemm::Parallelism;

/// Which GELU the upscaling uses (see [`crate::decoder`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Gelu {
    /// `0.5 x (1 + erf(x / sqrt 2))`, PyTorch's `nn.GELU()` default used by the reference.
    Erf,
    /// The tanh approximation, as candle-transformers' `MaskDecoder`.
    Tanh,
}

/// Row-major `dst (m x n) [+]= lhs (m x k) . rhs (k x n)` with explicit strides
/// (`*_rs` between rows, `*_cs` between columns), single-threaded.
///
/// Safety argument: every access the GEMM can make is checked against the slice lengths
/// below before the raw-pointer call.
#[allow(clippy::too_many_arguments)]
pub(crate) fn mm(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    (dst_rs, accumulate): (usize, bool),
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rs: usize, cs: usize, r: usize, c: usize| (r - 1) * rs + (c - 1) * cs;
    assert!(last(dst_rs, 1, m, n) < dst.len(), "mm: dst too short");
    if k > 0 {
        assert!(last(lhs_rs, lhs_cs, m, k) < lhs.len(), "mm: lhs too short");
        assert!(last(rhs_rs, rhs_cs, k, n) < rhs.len(), "mm: rhs too short");
    }
    // SAFETY: bounds checked above; dst does not alias lhs or rhs (distinct borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// Sum with 8 independent partial sums (vectorisable; the order is fixed, so deterministic).
#[inline(always)]
pub(crate) fn sum8(v: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let mut it = v.chunks_exact(8);
    for ch in &mut it {
        for (a, &x) in acc.iter_mut().zip(ch) {
            *a += x;
        }
    }
    acc.iter().sum::<f32>() + it.remainder().iter().sum::<f32>()
}

/// Dot product with 8 independent partial sums (fixed order).
#[inline(always)]
pub(crate) fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum()
}

/// Maximum with 8 partial maxima (vectorisable; `f32::max` in one chain is not).
#[inline(always)]
pub(crate) fn max8(v: &[f32]) -> f32 {
    let mut m8 = [f32::NEG_INFINITY; 8];
    let mut it = v.chunks_exact(8);
    for ch in &mut it {
        for (m, &x) in m8.iter_mut().zip(ch) {
            *m = if x > *m { x } else { *m };
        }
    }
    it.remainder()
        .iter()
        .chain(m8.iter())
        .fold(f32::NEG_INFINITY, |m, &x| m.max(x))
}

/// The rest of a row softmax once its maximum `mx` is known: `v <- exp(v - mx) / sum`, the
/// sum with 8 partial sums (fixed order). Shared by the decoder's, TinyViT's and the ViT's
/// attention rows.
#[inline(always)]
pub(crate) fn exp_normalize(v: &mut [f32], mx: f32) {
    let mut acc = [0f32; 8];
    let mut it = v.chunks_exact_mut(8);
    for ch in &mut it {
        for (a, x) in acc.iter_mut().zip(ch.iter_mut()) {
            *x = crate::kernels::exp_f32(*x - mx);
            *a += *x;
        }
    }
    let mut rem = 0f32;
    for x in it.into_remainder() {
        *x = crate::kernels::exp_f32(*x - mx);
        rem += *x;
    }
    let inv = 1.0 / (acc.iter().sum::<f32>() + rem);
    for x in v.iter_mut() {
        *x *= inv;
    }
}

/// In-place softmax of `v` after scaling by `1 / scale` (max subtracted first, as candle).
#[inline(always)]
pub(crate) fn softmax_scaled(v: &mut [f32], scale: f32) {
    let inv = 1.0 / scale;
    for x in v.iter_mut() {
        *x *= inv;
    }
    exp_normalize(v, max8(v));
}

/// Row-major (rows x cols) -> (cols x rows).
pub(crate) fn transpose(a: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0f32; a.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = a[r * cols + c];
        }
    }
    t
}

/// `dst[i] = gelu(src[i])`, written branch-free so that the compiler vectorises it.
#[inline(always)]
pub(crate) fn gelu_slice(dst: &mut [f32], src: &[f32], g: Gelu) {
    match g {
        Gelu::Erf => {
            for (d, &x) in dst.iter_mut().zip(src) {
                *d = 0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2));
            }
        }
        Gelu::Tanh => {
            let c = (2.0f32 / std::f32::consts::PI).sqrt();
            for (d, &x) in dst.iter_mut().zip(src) {
                // candle: 0.5 x (1 + tanh(sqrt(2/pi) x (1 + 0.044715 x^2))),
                // tanh(u) = 1 - 2 / (exp(2u) + 1).
                let u = c * x * (1.0 + 0.044715 * x * x);
                *d = 0.5 * x * (2.0 - 2.0 / (exp_f32(2.0 * u) + 1.0));
            }
        }
    }
}

/// exp in f32 without a library call (vectorisable): 2^n by the exponent bits, e^r on the
/// remainder |r| <= ln2 / 2 by its degree-6 Taylor polynomial (relative error < 2e-7);
/// the argument is clamped to [-87, 88] (results stay normal floats).
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let t = x * std::f32::consts::LOG2_E;
    // Round to nearest by the 1.5 * 2^23 trick; the integer then sits in the low mantissa
    // bits of `big`, which gives 2^n without a float-to-int conversion (vectorisable).
    let big = t + 12_582_912.0;
    let n = big - 12_582_912.0;
    let r = (t - n) * std::f32::consts::LN_2;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let two_n = (big.to_bits().wrapping_sub(0x4B40_0000).wrapping_add(127)) << 23;
    p * f32::from_bits(two_n)
}

/// erf to f32 accuracy (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7, plus f32 rounding).
#[inline(always)]
pub(crate) fn erf(x: f32) -> f32 {
    let xa = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * xa);
    let p = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152 + t * 1.061_405_4))));
    let y = 1.0 - p * exp_f32(-xa * xa);
    y.copysign(x)
}

/// Runtime dispatch of the stages: the same code compiled a second time with AVX2 enabled
/// (the element-wise loops then run 8 lanes wide instead of SSE2's 4). Rust does not contract
/// `a * b + c` into FMAs, so both versions give bit-identical results; the choice only
/// changes speed.
macro_rules! dispatch {
    ($(#[$doc:meta])* $name:ident, $avx:ident, $imp:ident, ($($arg:ident: $ty:ty),*)) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if grainbreak_volume::cpu::Avx2::detect().is_some() {
                // SAFETY: the CPU supports AVX2 (the token was just made).
                unsafe { $avx($($arg),*) };
                return;
            }
            $imp($($arg),*)
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $avx($($arg: $ty),*) {
            $imp($($arg),*)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::erf;

    #[test]
    fn erf_matches_reference_values() {
        // erf(0.5), erf(1), erf(2) to 10 digits (Abramowitz & Stegun table 7.1).
        for (x, want) in [
            (0.5f32, 0.520_499_877_8),
            (1.0, 0.842_700_792_9),
            (2.0, 0.995_322_265),
        ] {
            assert!((erf(x) as f64 - want).abs() < 3e-7, "erf({x})");
            assert!((erf(-x) as f64 + want).abs() < 3e-7);
        }
        assert!(erf(0.0).abs() < 3e-7);
    }
}
