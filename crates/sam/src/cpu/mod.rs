//! The image-side (4096-token) work of the mask decoder on the CPU, one prompt at a time, as
//! plain f32 loops and single-threaded GEMMs (the `gemm` crate that candle itself calls)
//! on contiguous channel-last buffers, with the prompts of a batch spread over rayon's
//! threads.
//!
//! Why: after the reassociations of [`crate::decoder`] the decoder is ~0.8 G multiply-adds per
//! prompt, but candle runs the element-wise steps around them (broadcast bias adds, residual
//! adds, layer norms and softmaxes over B x 4096 x 256 tensors, GELU) on one thread and
//! materialises an intermediate tensor for each. Here every prompt's image tokens live in one
//! 4096 x 256 buffer that each stage updates in place: the score products, the softmax, the
//! value GEMM and the residual, bias and layer norm in one pass over rows that are still in
//! cache, and the upscaling runs in bands of 256 pixels from the first GEMM to the written mask
//! pixels. Layer 1 reads layer 0's attention weights and norm statistics instead of its
//! explicit tokens where it can ([`t2i_layer1`], [`Scores::LowRank`]). The token-side work (7
//! tokens per prompt) stays with candle, batched.
//!
//! Determinism: each prompt is computed by one thread with `Parallelism::None` GEMMs, and no
//! reduction crosses prompts, so the result does not depend on the thread count or on which
//! prompts share a batch.

use crate::consts::{EMBED, HD, HT, N_TOK, TOKENS};
use crate::kernels::{sum8, Gelu};

#[cfg(target_arch = "x86_64")]
mod fma;
mod i2t;
mod t2i;
mod upscale;

use i2t::i2t_update_impl;
pub(crate) use i2t::{LowRank, Scores, Side};
use t2i::{t2i_aggregate_impl, t2i_layer1_impl, t2i_shared_impl};
pub(crate) use t2i::{L1Image, L1Weights};
use upscale::upscale_impl;
pub(crate) use upscale::{rows_times, Fold, Upscale};

/// Layer norm over the last axis of rows of `EMBED` values, in place (candle's formula:
/// biased variance, `eps` inside the square root).
pub(crate) struct Norm {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub eps: f32,
}

impl Norm {
    #[inline(always)]
    fn apply(&self, row: &mut [f32]) -> (f32, f32) {
        let n = row.len() as f32;
        let mean = sum8(row) / n;
        let mut acc = [0f32; 8];
        for ch in row.chunks_exact(8) {
            for (a, &x) in acc.iter_mut().zip(ch) {
                *a += (x - mean) * (x - mean);
            }
        }
        let var = acc.iter().sum::<f32>() / n;
        let inv = 1.0 / (var + self.eps).sqrt();
        for ((x, &w), &b) in row.iter_mut().zip(&self.w).zip(&self.b) {
            *x = (*x - mean) * inv * w + b;
        }
        (mean, inv)
    }
}

/// `out[t, n] (+)= sum_j q[t q_rs + j] kt[j ld + n]` for the 7 rows t, the 16 values j of one
/// head and `n < ld` (a multiple of 8), `out` rows `ld` apart: a head's 7 x 4096 x 16 score
/// product against image-side keys or queries stored transposed (one row per channel).
///
/// Why not the GEMM: its 16 x 6 tiles ran this shape at ~5.5 G multiply-adds/s, a quarter of
/// its speed on the decoder's large products; here the 7 x 8 accumulators stay in registers
/// over the 16 channels. (Measured only inside the decoder: with it and the transposed score
/// layout a 64-prompt batch went from ~1.30 to ~1.10 s.)
#[inline(always)]
fn k7(q: &[f32], q_rs: usize, kt: &[f32], ld: usize, out: &mut [f32], accumulate: bool) {
    assert!(ld % 8 == 0 && kt.len() >= HD * ld && out.len() >= (N_TOK - 1) * ld + ld);
    assert!(q.len() >= (N_TOK - 1) * q_rs + HD);
    let mut qv = [[0f32; HD]; N_TOK];
    for (t, r) in qv.iter_mut().enumerate() {
        r.copy_from_slice(&q[t * q_rs..t * q_rs + HD]);
    }
    for nb in (0..ld).step_by(8) {
        let mut acc = [[0f32; 8]; N_TOK];
        for j in 0..HD {
            let kv: &[f32; 8] = kt[j * ld + nb..j * ld + nb + 8].try_into().unwrap();
            for (a, qr) in acc.iter_mut().zip(&qv) {
                let x = qr[j];
                for l in 0..8 {
                    a[l] += x * kv[l];
                }
            }
        }
        for (t, a) in acc.iter().enumerate() {
            let o: &mut [f32; 8] = (&mut out[t * ld + nb..t * ld + nb + 8]).try_into().unwrap();
            if accumulate {
                for l in 0..8 {
                    o[l] += a[l];
                }
            } else {
                *o = *a;
            }
        }
    }
}

/// The image-to-token softmax on scores stored (56 x 4096), rows (h, t): at every image
/// token p and head h, over the head's 7 rows, after adding the row bias `kb` and scaling
/// (max subtracted first). Row-wise passes, so it vectorises over p. `tmp`: 2 x 4096.
#[inline(always)]
fn softmax7(s: &mut [f32], kb: &[f32], scale: f32, tmp: &mut [f32]) {
    let inv = 1.0 / scale;
    let (mx, sm) = tmp[..2 * TOKENS].split_at_mut(TOKENS);
    for (h, rows) in s.chunks_exact_mut(N_TOK * TOKENS).enumerate() {
        mx.fill(f32::NEG_INFINITY);
        for (t, row) in rows.chunks_exact_mut(TOKENS).enumerate() {
            let b = kb[h * N_TOK + t];
            for (x, m) in row.iter_mut().zip(mx.iter_mut()) {
                *x = (*x + b) * inv;
                *m = m.max(*x);
            }
        }
        sm.fill(0.0);
        for row in rows.chunks_exact_mut(TOKENS) {
            for ((x, &m), a) in row.iter_mut().zip(mx.iter()).zip(sm.iter_mut()) {
                *x = crate::kernels::exp_f32(*x - m);
                *a += *x;
            }
        }
        for (m, &a) in mx.iter_mut().zip(sm.iter()) {
            *m = 1.0 / a;
        }
        for row in rows.chunks_exact_mut(TOKENS) {
            for (x, &r) in row.iter_mut().zip(mx.iter()) {
                *x *= r;
            }
        }
    }
}

/// Per-thread scratch of the image-side stages.
pub(crate) struct Scratch {
    /// Image tokens + positional encoding (4096 x 256).
    kpe: Vec<f32>,
    /// Scores (4096 x 56 or 56 x 4096).
    s: Vec<f32>,
    /// Token-side product `vt . W` (56 x 256) of the folded upscaling.
    m: Vec<f32>,
    /// Upscaling band buffers.
    u1: Vec<f32>,
    u2: Vec<f32>,
}

/// Pixels per upscaling band (4 rows of the 64 x 64 grid).
const BAND: usize = 256;

impl Scratch {
    pub fn new() -> Self {
        Self {
            kpe: vec![0.0; TOKENS * EMBED],
            s: vec![0.0; TOKENS * HT],
            m: vec![0.0; HT * EMBED],
            u1: vec![0.0; BAND * EMBED],
            u2: vec![0.0; BAND * 4 * (EMBED / 8) * 4],
        }
    }
}

dispatch!(
    /// See [`i2t_update_impl`].
    i2t_update, i2t_update_avx2, i2t_update_impl,
    (keys: &mut [f32], scores: Scores<'_>, kt: &[f32], kb: &[f32],
     vt: &[f32], bo: &[f32], scale: f32, norm: &Norm, fold: &Fold, y: &mut [f32],
     side: Side<'_>, sc: &mut Scratch)
);
dispatch!(
    /// See [`t2i_aggregate_impl`].
    t2i_aggregate, t2i_aggregate_avx2, t2i_aggregate_impl,
    (keys: &[f32], pe: &[f32], qt: &[f32], qb: &[f32], scale: f32, agg: &mut [f32],
     sc: &mut Scratch)
);
dispatch!(
    /// See [`t2i_layer1_impl`].
    t2i_layer1, t2i_layer1_avx2, t2i_layer1_impl,
    (q: &[f32], z: &[f32], vt0: &[f32], a0: &[f32], stats0: &[f32], im: &L1Image,
     w: &L1Weights, scale: f32, out: &mut [f32], sc: &mut Scratch)
);
dispatch!(
    /// See [`t2i_shared_impl`].
    t2i_shared, t2i_shared_avx2, t2i_shared_impl,
    (q: &[f32], k0t: &[f32], v0: &[f32], scale: f32, out: &mut [f32], sc: &mut Scratch)
);
dispatch!(
    /// See [`upscale_impl`].
    upscale_portable, upscale_avx2, upscale_impl,
    (y: &[f32], stats: &[f32], fold: &Fold, up: &Upscale, hyper: &[f32], g: Gelu,
     out: &mut [f32], sc: &mut Scratch)
);

/// See [`upscale_impl`]; with the erf GELU on a CPU with AVX2 and FMA, [`fma::upscale_erf`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn upscale(
    y: &[f32],
    stats: &[f32],
    fold: &Fold,
    up: &Upscale,
    hyper: &[f32],
    g: Gelu,
    portable: bool,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    #[cfg(target_arch = "x86_64")]
    if g == Gelu::Erf && !portable {
        if let Some(t) = grainbreak_volume::cpu::Avx2Fma::detect() {
            fma::upscale_erf(t, y, stats, fold, up, hyper, out, sc);
            return;
        }
    }
    upscale_portable(y, stats, fold, up, hyper, g, out, sc)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::consts::HEADS;
    use crate::kernels::softmax_scaled;

    /// Deterministic pseudo-random values in [-a, a] (xorshift).
    fn rnd(n: usize, a: f32, seed: &mut u64) -> Vec<f32> {
        (0..n)
            .map(|_| {
                *seed ^= *seed << 13;
                *seed ^= *seed >> 7;
                *seed ^= *seed << 17;
                a * ((*seed >> 40) as f32 / (1u64 << 23) as f32 - 1.0)
            })
            .collect()
    }

    fn norm(n: usize, seed: &mut u64) -> Norm {
        Norm {
            w: rnd(n, 1.0, seed).iter().map(|x| 1.0 + 0.5 * x).collect(),
            b: rnd(n, 0.3, seed),
            eps: 1e-6,
        }
    }

    /// The register-blocked head product against the plain triple loop, both modes.
    #[test]
    fn k7_matches_the_plain_product() {
        let s = &mut 0x1234_5678_9abc_def1u64;
        let (q_rs, ld) = (128, 64);
        let q = rnd(N_TOK * q_rs, 1.0, s);
        let kt = rnd(HD * ld, 1.0, s);
        let init = rnd(N_TOK * ld, 1.0, s);
        for accumulate in [false, true] {
            let mut out = init.clone();
            k7(&q[16..], q_rs, &kt, ld, &mut out, accumulate);
            for t in 0..N_TOK {
                for n in 0..ld {
                    let mut want = 0f32;
                    for j in 0..HD {
                        want += q[16 + t * q_rs + j] * kt[j * ld + n];
                    }
                    if accumulate {
                        want += init[t * ld + n];
                    }
                    let got = out[t * ld + n];
                    assert!((got - want).abs() <= 1e-5, "({t}, {n}): {got} vs {want}");
                }
            }
        }
    }

    /// The (56 x 4096) softmax over each head's 7 rows against the per-group softmax of the
    /// transposed scores.
    #[test]
    fn softmax7_matches_the_grouped_softmax() {
        let s = &mut 0x0bad_cafe_f00d_d00du64;
        let kb = rnd(HT, 2.0, s);
        let scores = rnd(HT * TOKENS, 8.0, s);
        let mut a = scores.clone();
        let mut tmp = vec![0f32; 2 * TOKENS];
        softmax7(&mut a, &kb, 4.0, &mut tmp);
        for p in (0..TOKENS).step_by(97) {
            let mut row: Vec<f32> = (0..HT).map(|r| scores[r * TOKENS + p] + kb[r]).collect();
            for g in row.chunks_exact_mut(N_TOK) {
                softmax_scaled(g, 4.0);
            }
            for (r, &want) in row.iter().enumerate() {
                let got = a[r * TOKENS + p];
                assert!(
                    (got - want).abs() <= 1e-6,
                    "row {r}, token {p}: {got} vs {want}"
                );
            }
        }
        for h in 0..HEADS {
            let sum: f32 = (0..N_TOK).map(|t| a[(h * N_TOK + t) * TOKENS + 5]).sum();
            assert!((sum - 1.0).abs() < 1e-5);
        }
    }

    /// The AVX2 + FMA upscaling against the portable loops on the same random inputs:
    /// equal to rounding (FMA, summation order), every pixel of the three masks written.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fma_upscale_matches_the_portable_loops() {
        let Some(t) = grainbreak_volume::cpu::Avx2Fma::detect() else {
            return;
        };
        let s = &mut 0x9e37_79b9_7f4a_7c15u64;
        let (n0, n1) = (norm(EMBED, s), norm(EMBED, s));
        let fold = Fold::new(
            &rnd(EMBED * EMBED, 0.1, s),
            &n0,
            &n1,
            &rnd(EMBED, 0.2, s),
            &rnd(EMBED, 0.2, s),
        );
        let b1 = rnd(EMBED / 4, 0.2, s);
        let b2 = rnd(EMBED / 8, 0.2, s);
        let up = Upscale {
            b1: [&b1[..]; 4].concat(),
            ln: norm(EMBED / 4, s),
            w2: rnd(EMBED / 4 * EMBED / 2, 0.3, s),
            b2: [&b2[..]; 4].concat(),
        };
        let y = rnd(TOKENS * EMBED, 3.0, s);
        let stats: Vec<f32> = rnd(2 * TOKENS, 1.0, s)
            .chunks(2)
            .flat_map(|c| [c[0], 1.25 + c[1]])
            .collect();
        let hyper = rnd(3 * EMBED / 8, 1.0, s);
        const P: usize = 256 * 256;
        let mut sc = Scratch::new();
        let mut a = vec![f32::NAN; 3 * P];
        let mut b = vec![f32::NAN; 3 * P];
        upscale_portable(&y, &stats, &fold, &up, &hyper, Gelu::Erf, &mut a, &mut sc);
        fma::upscale_erf(t, &y, &stats, &fold, &up, &hyper, &mut b, &mut sc);
        let scale = a.iter().fold(0f32, |m, x| m.max(x.abs()));
        let d = a
            .iter()
            .zip(&b)
            .fold(0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(
            b.iter().all(|x| x.is_finite()),
            "unwritten or non-finite pixels"
        );
        assert!(scale > 0.1, "degenerate test masks (max {scale})");
        assert!(
            d <= 2e-6 * scale,
            "fma vs portable upscaling: {d} (scale {scale})"
        );
    }
}
