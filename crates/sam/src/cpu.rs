//! The image-side (4096-token) work of the mask decoder on the CPU, one prompt at a time, as
//! plain f32 loops and single-threaded GEMMs (the `gemm` crate that candle itself calls)
//! on contiguous channel-last buffers, with the prompts of a batch spread over rayon's
//! threads.
//!
//! Why: after the reassociations of [`crate::decoder`] the decoder is ~0.8 G multiply-adds per
//! prompt, but candle runs the element-wise steps around them (broadcast bias adds, residual
//! adds, layer norms and softmaxes over B x 4096 x 256 tensors, GELU) on one thread and
//! materialises an intermediate tensor for each. Here every prompt's image tokens live in one
//! 4096 x 256 buffer that each stage updates in place: the score GEMM, the softmax, the value
//! GEMM accumulated onto the residual (bias pre-added), and the layer norm are one pass over
//! rows that are still in cache, and the upscaling runs in bands of 256 pixels from the first
//! GEMM to the written mask pixels. The token-side work (7 tokens per prompt) stays with
//! candle, batched.
//!
//! Determinism: each prompt is computed by one thread with `Parallelism::None` GEMMs, and no
//! reduction crosses prompts, so the result does not depend on the thread count or on which
//! prompts share a batch.

use crate::decoder::{gelu_slice, Gelu, EMBED, GRID};
use gemm::Parallelism;

pub(crate) const TOKENS: usize = GRID * GRID;
/// Attention heads of every decoder attention.
pub(crate) const HEADS: usize = 8;
/// Tokens per prompt: IoU, 4 mask tokens, point, padding point.
pub(crate) const NT: usize = 7;
/// Head x token columns of the cross-attention score matrices.
pub(crate) const HT: usize = HEADS * NT;

/// Row-major `dst (m x n) [+]= lhs (m x k) . rhs (k x n)` with explicit strides
/// (`*_rs` between rows, `*_cs` between columns), single-threaded.
///
/// Safety argument: every access the GEMM can make is checked against the slice lengths
/// below before the raw-pointer call.
#[allow(clippy::too_many_arguments)]
fn mm(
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

/// Layer norm over the last axis of rows of `EMBED` values, in place (candle's formula:
/// biased variance, `eps` inside the square root).
pub(crate) struct Norm {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub eps: f32,
}

impl Norm {
    #[inline(always)]
    fn apply(&self, row: &mut [f32]) {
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
    }
}

/// Sum with 8 independent partial sums (vectorisable; the order is fixed, so deterministic).
#[inline(always)]
fn sum8(v: &[f32]) -> f32 {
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
fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum()
}

/// In-place softmax of `v` after scaling by `1 / scale` (max subtracted first, as candle).
#[inline(always)]
fn softmax_scaled(v: &mut [f32], scale: f32) {
    let inv = 1.0 / scale;
    let mut mx = f32::NEG_INFINITY;
    for x in v.iter_mut() {
        *x *= inv;
        mx = mx.max(*x);
    }
    for x in v.iter_mut() {
        *x = crate::decoder::exp_f32(*x - mx);
    }
    let s = 1.0 / sum8(v);
    for x in v.iter_mut() {
        *x *= s;
    }
}

/// Per-thread scratch of the image-side stages.
pub(crate) struct Scratch {
    /// Image tokens + positional encoding (4096 x 256).
    kpe: Vec<f32>,
    /// Scores (4096 x 56 or 56 x 4096).
    s: Vec<f32>,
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
            u1: vec![0.0; BAND * EMBED],
            u2: vec![0.0; BAND * 4 * (EMBED / 8) * 4],
        }
    }
}

/// Image-to-token attention of one prompt applied to its image tokens in place:
/// `keys <- norm(keys + softmax_t(q_img . kt / scale) . vt + bo)`, with the query projection
/// already folded into `kt` (56 x `kdim`, rows (h, t)), `kb` (56) its bias term, and the value
/// and output projections into `vt` (56 x 256).
///
/// `q_img`: `Some((q, q_rs, heads_d))` for shared per-head queries (layer 0: (4096 x 128)
/// channel-last, `kt` then holds per head the 16-dimensional keys and only the block of head
/// h is used), or `None` to use `keys + pe` (layer 1).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn i2t_update_impl(
    keys: &mut [f32],
    shared_q: Option<&[f32]>,
    pe: &[f32],
    kt: &[f32],
    kb: &[f32],
    vt: &[f32],
    bo: &[f32],
    scale: f32,
    norm: &Norm,
    sc: &mut Scratch,
) {
    let s = &mut sc.s[..TOKENS * HT];
    match shared_q {
        Some(q0) => {
            // Per head h: (4096 x 16) . (16 x 7); q0 columns (h, j), kt rows (t) of 128 (h, j).
            let hd = q0.len() / TOKENS / HEADS;
            for h in 0..HEADS {
                mm(
                    (TOKENS, NT, hd),
                    &mut s[h * NT..],
                    (HT, false),
                    &q0[h * hd..],
                    (HEADS * hd, 1),
                    &kt[h * hd..],
                    (1, HEADS * hd),
                );
            }
        }
        None => {
            for ((k, &p), d) in keys.iter().zip(pe).zip(sc.kpe.iter_mut()) {
                *d = k + p;
            }
            mm(
                (TOKENS, HT, EMBED),
                s,
                (HT, false),
                &sc.kpe,
                (EMBED, 1),
                kt,
                (1, EMBED),
            );
        }
    }
    for row in s.chunks_exact_mut(HT) {
        for (x, &b) in row.iter_mut().zip(kb) {
            *x += b;
        }
        for g in row.chunks_exact_mut(NT) {
            softmax_scaled(g, scale);
        }
    }
    for row in keys.chunks_exact_mut(EMBED) {
        for (x, &b) in row.iter_mut().zip(bo) {
            *x += b;
        }
    }
    mm(
        (TOKENS, EMBED, HT),
        keys,
        (EMBED, true),
        s,
        (HT, 1),
        vt,
        (EMBED, 1),
    );
    for row in keys.chunks_exact_mut(EMBED) {
        norm.apply(row);
    }
}

/// Token-to-image attention of one prompt with the key projection folded into `qt`
/// (56 x 256, rows (h, t)) and `qb` (56): `agg = softmax_p((qt . (keys + pe)^T + qb) / scale)
/// . keys` (56 x 256); the value and output projections are applied by the caller on the
/// token side.
#[inline(always)]
fn t2i_aggregate_impl(
    keys: &[f32],
    pe: &[f32],
    qt: &[f32],
    qb: &[f32],
    scale: f32,
    agg: &mut [f32],
    sc: &mut Scratch,
) {
    for ((k, &p), d) in keys.iter().zip(pe).zip(sc.kpe.iter_mut()) {
        *d = k + p;
    }
    let s = &mut sc.s[..HT * TOKENS];
    mm(
        (HT, TOKENS, EMBED),
        s,
        (TOKENS, false),
        qt,
        (EMBED, 1),
        &sc.kpe,
        (1, EMBED),
    );
    for (row, &b) in s.chunks_exact_mut(TOKENS).zip(qb) {
        for x in row.iter_mut() {
            *x += b;
        }
        softmax_scaled(row, scale);
    }
    mm(
        (HT, EMBED, TOKENS),
        agg,
        (EMBED, false),
        s,
        (TOKENS, 1),
        keys,
        (EMBED, 1),
    );
}

/// Upscaling weights in GEMM form (see `decoder::convt_as_gemm`).
pub(crate) struct Upscale {
    /// (256 x 4*64), columns (i1, j1, o).
    pub w1: Vec<f32>,
    /// (64), the first convolution's bias.
    pub b1: Vec<f32>,
    pub ln: Norm,
    /// (64 x 4*32), columns (i2, j2, o).
    pub w2: Vec<f32>,
    /// (32), the second convolution's bias.
    pub b2: Vec<f32>,
}

/// The upscaling of one prompt: its final image tokens `keys` (4096 x 256) through both
/// transposed convolutions (GEMMs), layer norm, GELUs, and the hypernetwork product with
/// `hyper` (3 x 32), written as three 256 x 256 row-major masks into `out` (pixel shuffle
/// included). Bands of 256 grid pixels go from the first GEMM to the output without leaving
/// the cache.
#[inline(always)]
fn upscale_impl(
    keys: &[f32],
    up: &Upscale,
    hyper: &[f32],
    g: Gelu,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    let (c1, c2) = (EMBED / 4, EMBED / 8);
    const P: usize = 256 * 256;
    for band in 0..TOKENS / BAND {
        let rows = &keys[band * BAND * EMBED..(band + 1) * BAND * EMBED];
        mm(
            (BAND, 4 * c1, EMBED),
            &mut sc.u1,
            (4 * c1, false),
            rows,
            (EMBED, 1),
            &up.w1,
            (4 * c1, 1),
        );
        let mut tmp = [0f32; 64];
        for row in sc.u1.chunks_exact_mut(c1) {
            for ((t, &x), &c) in tmp.iter_mut().zip(row.iter()).zip(&up.b1) {
                *t = x + c;
            }
            up.ln.apply(&mut tmp[..c1]);
            gelu_slice(row, &tmp[..c1], g);
        }
        mm(
            (BAND * 4, 4 * c2, c1),
            &mut sc.u2,
            (4 * c2, false),
            &sc.u1,
            (c1, 1),
            &up.w2,
            (4 * c2, 1),
        );
        let mut pre = [0f32; 128];
        let mut act = [0f32; 128];
        // Rows of 4 x 32: one sub-pixel (y, x, i1, j1) and its 4 (i2, j2) outputs.
        for (ql, px4) in sc.u2.chunks_exact(4 * c2).enumerate() {
            for (s4, p) in pre.chunks_exact_mut(c2).enumerate() {
                for ((d, &x), &c) in p.iter_mut().zip(&px4[s4 * c2..]).zip(&up.b2) {
                    *d = x + c;
                }
            }
            gelu_slice(&mut act, &pre, g);
            let q = band * BAND * 4 + ql; // q = ((y * 64 + x) * 2 + i1) * 2 + j1
            let (j1, i1) = (q & 1, (q >> 1) & 1);
            let (x, y) = ((q >> 2) & 63, q >> 8);
            for s4 in 0..4 {
                let (i2, j2) = (s4 >> 1, s4 & 1);
                let pix = (4 * y + 2 * i1 + i2) * 256 + 4 * x + 2 * j1 + j2;
                let a = &act[s4 * c2..(s4 + 1) * c2];
                for k in 0..3 {
                    out[k * P + pix] = dot8(a, &hyper[k * c2..(k + 1) * c2]);
                }
            }
        }
    }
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
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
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

dispatch!(
    /// See [`i2t_update_impl`].
    i2t_update, i2t_update_avx2, i2t_update_impl,
    (keys: &mut [f32], shared_q: Option<&[f32]>, pe: &[f32], kt: &[f32], kb: &[f32],
     vt: &[f32], bo: &[f32], scale: f32, norm: &Norm, sc: &mut Scratch)
);
dispatch!(
    /// See [`t2i_aggregate_impl`].
    t2i_aggregate, t2i_aggregate_avx2, t2i_aggregate_impl,
    (keys: &[f32], pe: &[f32], qt: &[f32], qb: &[f32], scale: f32, agg: &mut [f32],
     sc: &mut Scratch)
);
dispatch!(
    /// See [`upscale_impl`].
    upscale, upscale_avx2, upscale_impl,
    (keys: &[f32], up: &Upscale, hyper: &[f32], g: Gelu, out: &mut [f32], sc: &mut Scratch)
);
