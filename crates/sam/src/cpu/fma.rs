//! The upscaling tail ([`super::upscale`]) with AVX2 + FMA intrinsics, for the reference's
//! exact (erf) GELU.
//!
//! Why: after the decoder's reassociations the upscaling's element-wise work (layer norm over
//! 64 channels at 16384 sub-pixels, 3 M erf GELUs and the 3 x 32 hypernetwork dot products
//! at 65536 pixels per prompt) cost as much as its matrix product. The portable loops
//! vectorise but cannot use FMA (Rust does not contract `a * b + c`) and end each of the
//! 196 608 dot products with a scalar horizontal sum; here the GELU is evaluated 8 lanes at
//! a time with FMA and the dot products of one pixel row are reduced together.
//!
//! Same formulas as the portable path (the Abramowitz & Stegun erf, the same exp scheme with
//! a Cody-Waite split of ln 2); results differ from it by rounding only (FMA, summation
//! order), and are deterministic on a given CPU.

use super::{Fold, Scratch, Upscale, BAND};
use crate::consts::{EMBED, TOKENS};
use crate::kernels::mm;
use std::arch::x86_64::*;

#[inline(always)]
unsafe fn set(x: f32) -> __m256 {
    _mm256_set1_ps(x)
}

#[inline(always)]
unsafe fn hsum(v: __m256) -> f32 {
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
    _mm_cvtss_f32(s)
}

/// e^x for x <= 0 (the GELU's exp(-z^2)); clamped at -87 so that 2^n stays normal.
#[inline(always)]
unsafe fn exp_neg8(x: __m256) -> __m256 {
    let x = _mm256_max_ps(x, set(-87.0));
    let big = _mm256_fmadd_ps(x, set(std::f32::consts::LOG2_E), set(12_582_912.0));
    let n = _mm256_sub_ps(big, set(12_582_912.0));
    // r = x - n ln2 in two parts (ln2 = 355/512 - 2.12194440e-4, the first exact).
    let r = _mm256_fnmadd_ps(n, set(355.0 / 512.0), x);
    let r = _mm256_fnmadd_ps(n, set(-2.121_944_4e-4), r);
    let mut p = set(1.0 / 720.0);
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = _mm256_fmadd_ps(p, r, set(c));
    }
    let two_n = _mm256_slli_epi32(
        _mm256_add_epi32(
            _mm256_sub_epi32(_mm256_castps_si256(big), _mm256_set1_epi32(0x4B40_0000)),
            _mm256_set1_epi32(127),
        ),
        23,
    );
    _mm256_mul_ps(p, _mm256_castsi256_ps(two_n))
}

/// `0.5 x (1 + erf(x / sqrt 2))` with erf from Abramowitz & Stegun 7.1.26 (as
/// `decoder::gelu_slice`).
#[inline(always)]
unsafe fn gelu8(x: __m256) -> __m256 {
    let sign = set(-0.0);
    let z = _mm256_mul_ps(x, set(std::f32::consts::FRAC_1_SQRT_2));
    let za = _mm256_andnot_ps(sign, z);
    let t = _mm256_div_ps(set(1.0), _mm256_fmadd_ps(za, set(0.327_591_1), set(1.0)));
    let mut p = set(1.061_405_4);
    for c in [-1.453_152, 1.421_413_7, -0.284_496_74, 0.254_829_6] {
        p = _mm256_fmadd_ps(p, t, set(c));
    }
    p = _mm256_mul_ps(p, t);
    let e = exp_neg8(_mm256_mul_ps(_mm256_xor_ps(za, sign), za));
    let y = _mm256_fnmadd_ps(p, e, set(1.0));
    let erf = _mm256_or_ps(y, _mm256_and_ps(z, sign));
    let hx = _mm256_mul_ps(x, set(0.5));
    _mm256_fmadd_ps(hx, erf, hx)
}

/// See [`super::upscale_impl`]; the erf GELU only. Safe: the token proves the CPU runs
/// AVX2 and FMA.
#[allow(clippy::too_many_arguments)]
pub(crate) fn upscale_erf(
    _cpu: grainbreak_volume::cpu::Avx2Fma,
    y: &[f32],
    stats: &[f32],
    fold: &Fold,
    up: &Upscale,
    hyper: &[f32],
    out: &mut [f32],
    sc: &mut Scratch,
) {
    // SAFETY: an Avx2Fma token exists only where the CPU has AVX2 and FMA.
    unsafe { upscale_erf_avx2_fma(y, stats, fold, up, hyper, out, sc) }
}

/// # Safety
/// The CPU must support AVX2 and FMA.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
unsafe fn upscale_erf_avx2_fma(
    y: &[f32],
    stats: &[f32],
    fold: &Fold,
    up: &Upscale,
    hyper: &[f32],
    out: &mut [f32],
    sc: &mut Scratch,
) {
    const C1: usize = EMBED / 4;
    const C2: usize = EMBED / 8;
    const P: usize = 256 * 256;
    assert!(y.len() >= TOKENS * EMBED && stats.len() >= 2 * TOKENS);
    assert!(out.len() >= 3 * P && hyper.len() >= 3 * C2);
    assert!(sc.u1.len() >= BAND * EMBED && sc.u2.len() >= BAND * 16 * C2);
    assert!(fold.c1.len() == EMBED && fold.d1.len() == EMBED && up.b1.len() >= C1);
    assert!(up.ln.w.len() == C1 && up.ln.b.len() == C1 && up.b2.len() >= C2);
    // d1 + b1 per column (i, j, o).
    let mut db = [0f32; EMBED];
    for (i, d) in db.iter_mut().enumerate() {
        *d = fold.d1[i] + up.b1[i % C1];
    }
    let ld = |s: &[f32], i: usize| _mm256_loadu_ps(s.as_ptr().add(i));
    let mut h = [[set(0.0); 4]; 3];
    for (m, hm) in h.iter_mut().enumerate() {
        for (k, v) in hm.iter_mut().enumerate() {
            *v = ld(hyper, m * C2 + 8 * k);
        }
    }
    let mut b2 = [set(0.0); 4];
    for (k, v) in b2.iter_mut().enumerate() {
        *v = ld(&up.b2, 8 * k);
    }
    let eps = up.ln.eps;
    for band in 0..TOKENS / BAND {
        // First convolution from its fold, its bias, layer norm over 64 channels, GELU.
        for pl in 0..BAND {
            let p = band * BAND + pl;
            let (mu, inv) = (stats[2 * p], stats[2 * p + 1]);
            let (vinv, vmi) = (set(inv), set(-inv * mu));
            for ij in 0..4 {
                let base = ij * C1;
                let mut v = [set(0.0); 8];
                let mut sum = set(0.0);
                for (k, vk) in v.iter_mut().enumerate() {
                    let o = base + 8 * k;
                    *vk = _mm256_fmadd_ps(
                        vinv,
                        ld(y, p * EMBED + o),
                        _mm256_fmadd_ps(vmi, ld(&fold.c1, o), ld(&db, o)),
                    );
                    sum = _mm256_add_ps(sum, *vk);
                }
                let mean = set(hsum(sum) / C1 as f32);
                let mut var = set(0.0);
                for vk in v.iter_mut() {
                    *vk = _mm256_sub_ps(*vk, mean);
                    var = _mm256_fmadd_ps(*vk, *vk, var);
                }
                let rstd = set(1.0 / (hsum(var) / C1 as f32 + eps).sqrt());
                let dst = sc.u1.as_mut_ptr().add(pl * EMBED + base);
                for (k, vk) in v.iter().enumerate() {
                    let n = _mm256_fmadd_ps(
                        _mm256_mul_ps(*vk, rstd),
                        ld(&up.ln.w, 8 * k),
                        ld(&up.ln.b, 8 * k),
                    );
                    _mm256_storeu_ps(dst.add(8 * k), gelu8(n));
                }
            }
        }
        mm(
            (BAND * 4, 4 * C2, C1),
            &mut sc.u2,
            (4 * C2, false),
            &sc.u1,
            (C1, 1),
            &up.w2,
            (4 * C2, 1),
        );
        // Rows of 4 x 32: one sub-pixel (y, x, i1, j1) and its 4 (i2, j2) outputs.
        for ql in 0..BAND * 4 {
            let row = ql * 4 * C2;
            let mut acc = [[set(0.0); 4]; 3];
            #[allow(clippy::needless_range_loop)]
            for s4 in 0..4 {
                for k in 0..4 {
                    let a = gelu8(_mm256_add_ps(ld(&sc.u2, row + s4 * C2 + 8 * k), b2[k]));
                    for m in 0..3 {
                        acc[m][s4] = _mm256_fmadd_ps(a, h[m][k], acc[m][s4]);
                    }
                }
            }
            let q = band * BAND * 4 + ql; // q = ((y * 64 + x) * 2 + i1) * 2 + j1
            let (j1, i1) = (q & 1, (q >> 1) & 1);
            let (x, yy) = ((q >> 2) & 63, q >> 8);
            let (r0, c0) = (4 * yy + 2 * i1, 4 * x + 2 * j1);
            for (m, am) in acc.iter().enumerate() {
                let h01 = _mm256_hadd_ps(am[0], am[1]);
                let h23 = _mm256_hadd_ps(am[2], am[3]);
                let hh = _mm256_hadd_ps(h01, h23);
                // (s4 = 0, 1, 2, 3) = (i2, j2) = (0, 0), (0, 1), (1, 0), (1, 1).
                let v = _mm_add_ps(_mm256_castps256_ps128(hh), _mm256_extractf128_ps(hh, 1));
                let o = out.as_mut_ptr().add(m * P + r0 * 256 + c0);
                _mm_storel_pd(o as *mut f64, _mm_castps_pd(v));
                _mm_storeh_pd(o.add(256) as *mut f64, _mm_castps_pd(v));
            }
        }
    }
}
