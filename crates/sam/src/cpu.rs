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

use crate::decoder::{gelu_slice, Gelu, EMBED, GRID};
use gemm::Parallelism;

#[cfg(target_arch = "x86_64")]
mod fma;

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
            *x = crate::decoder::exp_f32(*x - mx);
            *a += *x;
        }
    }
    let mut rem = 0f32;
    for x in it.into_remainder() {
        *x = crate::decoder::exp_f32(*x - mx);
        rem += *x;
    }
    let inv = 1.0 / (acc.iter().sum::<f32>() + rem);
    for x in v.iter_mut() {
        *x *= inv;
    }
}

/// In-place softmax of `v` after scaling by `1 / scale` (max subtracted first, as candle).
#[inline(always)]
fn softmax_scaled(v: &mut [f32], scale: f32) {
    let inv = 1.0 / scale;
    for x in v.iter_mut() {
        *x *= inv;
    }
    exp_normalize(v, max8(v));
}

/// Head width of every decoder cross attention (128 / 8).
const HD: usize = 16;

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
    assert!(ld % 8 == 0 && kt.len() >= HD * ld && out.len() >= (NT - 1) * ld + ld);
    assert!(q.len() >= (NT - 1) * q_rs + HD);
    let mut qv = [[0f32; HD]; NT];
    for (t, r) in qv.iter_mut().enumerate() {
        r.copy_from_slice(&q[t * q_rs..t * q_rs + HD]);
    }
    for nb in (0..ld).step_by(8) {
        let mut acc = [[0f32; 8]; NT];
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
    for (h, rows) in s.chunks_exact_mut(NT * TOKENS).enumerate() {
        mx.fill(f32::NEG_INFINITY);
        for (t, row) in rows.chunks_exact_mut(TOKENS).enumerate() {
            let b = kb[h * NT + t];
            for (x, m) in row.iter_mut().zip(mx.iter_mut()) {
                *x = (*x + b) * inv;
                *m = m.max(*x);
            }
        }
        sm.fill(0.0);
        for row in rows.chunks_exact_mut(TOKENS) {
            for ((x, &m), a) in row.iter_mut().zip(mx.iter()).zip(sm.iter_mut()) {
                *x = crate::decoder::exp_f32(*x - m);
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

/// Image-to-token attention of one prompt applied to its image tokens in place:
/// `keys <- norm(keys + softmax_t(q_img . kt / scale) . vt + bo)`, with the query projection
/// already folded into `kt` (56 x `kdim`, rows (h, t)), `kb` (56) its bias term, and the value
/// and output projections into `vt` (56 x 256).
///
/// `scores`: how the 4096 x 56 scores are formed, see [`Scores`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn i2t_update_impl(
    keys: &mut [f32],
    scores: Scores<'_>,
    kt: &[f32],
    kb: &[f32],
    vt: &[f32],
    bo: &[f32],
    scale: f32,
    norm: &Norm,
    fold: &Fold,
    y: &mut [f32],
    mut side: Side<'_>,
    sc: &mut Scratch,
) {
    let s = &mut sc.s[..TOKENS * HT];
    match scores {
        Scores::Shared(q0t) => {
            // Per head h: (7 x 16) . (16 x 4096); kt rows (t) of 128 (h, j), q0t rows (h, j).
            for h in 0..HEADS {
                k7(
                    &kt[h * HD..],
                    HEADS * HD,
                    &q0t[h * HD * TOKENS..],
                    TOKENS,
                    &mut s[h * NT * TOKENS..],
                    false,
                );
            }
        }
        Scores::LowRank(l) => {
            let inner = l.k.len() / NT;
            // kt w0, its row sums c and the rows' b0 terms e.
            let ktw = &mut sc.m[..HT * EMBED];
            let (mut c, mut e) = ([0f32; HT], [0f32; HT]);
            for (r, (row, src)) in ktw
                .chunks_exact_mut(EMBED)
                .zip(kt.chunks_exact(EMBED))
                .enumerate()
            {
                for ((d, &k), &w) in row.iter_mut().zip(src).zip(l.w0) {
                    *d = k * w;
                }
                c[r] = sum8(row);
                e[r] = dot8(src, l.b0);
            }
            // The rank-56 part A0 (vt0 (kt w0)^T) and the shared part per head, scaled per
            // token, then the positional part per head.
            // gT[r, c] = (kt w0)_r . vt0_c, then s = gT A0 (A0 stored (56 x 4096)).
            let g = &mut sc.kpe[..HT * HT];
            mm(
                (HT, HT, EMBED),
                g,
                (HT, false),
                ktw,
                (EMBED, 1),
                l.vt0,
                (1, EMBED),
            );
            mm(
                (HT, TOKENS, HT),
                s,
                (TOKENS, false),
                g,
                (HT, 1),
                l.a0,
                (TOKENS, 1),
            );
            // (A loop, not a closure: a closure would be compiled without AVX2.)
            for h in 0..HEADS {
                k7(
                    &l.k[h * HD..],
                    inner,
                    &l.qs[h * HD * TOKENS..],
                    TOKENS,
                    &mut s[h * NT * TOKENS..],
                    true,
                );
            }
            let (mu, iv) = l.stats0.split_at(TOKENS);
            for ((row, &cr), &er) in s.chunks_exact_mut(TOKENS).zip(&c).zip(&e) {
                for ((x, &m), &i) in row.iter_mut().zip(mu).zip(iv) {
                    *x = i * (*x - m * cr) + er;
                }
            }
            for h in 0..HEADS {
                k7(
                    &l.k[h * HD..],
                    inner,
                    &l.qp[h * HD * TOKENS..],
                    TOKENS,
                    &mut s[h * NT * TOKENS..],
                    true,
                );
            }
        }
    }
    softmax7(s, kb, scale, &mut sc.u1);
    if let Side::Layer0 { a0, .. } = &mut side {
        a0.copy_from_slice(s);
    }
    // Layer 0 writes `A vt` and adds the image's `src + bo0` in the norm pass below; layer 1
    // accumulates onto its tokens and adds `bo1` there.
    let layer0 = matches!(side, Side::Layer0 { .. });
    mm(
        (TOKENS, EMBED, HT),
        keys,
        (EMBED, !layer0),
        s,
        (1, TOKENS),
        vt,
        (EMBED, 1),
    );
    // The folded first upscaling GEMM: y (+)= s . (vt . W) (see [`Fold`]); layer 0 adds the
    // image part `src . W0'` in the norm pass.
    let w = if layer0 { &fold.w0 } else { &fold.w1 };
    mm(
        (HT, EMBED, EMBED),
        &mut sc.m,
        (EMBED, false),
        vt,
        (EMBED, 1),
        w,
        (EMBED, 1),
    );
    mm(
        (TOKENS, EMBED, HT),
        y,
        (EMBED, !layer0),
        s,
        (1, TOKENS),
        &sc.m,
        (EMBED, 1),
    );
    for (p, (row, yr)) in keys
        .chunks_exact_mut(EMBED)
        .zip(y.chunks_exact_mut(EMBED))
        .enumerate()
    {
        match &side {
            Side::Layer0 { src_bo, .. } => {
                for (x, &b) in row.iter_mut().zip(&src_bo[p * EMBED..(p + 1) * EMBED]) {
                    *x += b;
                }
            }
            Side::Layer1 { .. } => {
                for (x, &b) in row.iter_mut().zip(bo) {
                    *x += b;
                }
            }
        }
        let (mu, inv) = norm.apply(row);
        match &mut side {
            Side::Layer0 { stats, s_img, .. } => {
                stats[p] = mu;
                stats[TOKENS + p] = inv;
                let si = &s_img[p * EMBED..(p + 1) * EMBED];
                for ((((v, &sv), &e), &c), &f) in yr
                    .iter_mut()
                    .zip(si)
                    .zip(&fold.e0)
                    .zip(&fold.c0)
                    .zip(&fold.f1)
                {
                    *v = inv * (*v + sv + e - mu * c) + f;
                }
            }
            Side::Layer1 { stats } => {
                stats[2 * p] = mu;
                stats[2 * p + 1] = inv;
            }
        }
    }
}

/// The image-to-token scores `(keys + pe) . kt` of [`i2t_update`].
pub(crate) enum Scores<'a> {
    /// Layer 0: the image's shared queries (stored transposed, 128 x 4096); `kt` then holds
    /// the prompt's 7 x 128 keys and the scores of head h use its 16 columns only.
    Shared(&'a [f32]),
    /// Layer 1 from layer 0's form of the tokens (see [`t2i_layer1`]): with
    /// `kt_r = W_q,h^T k_ht`, `(keys1_p + pe_p) . kt_r = inv0_p (QS_h[p] . k_ht +
    /// (A0 vt0 (kt w0)^T)[p, r] - mu0_p (w0 . kt_r)) + b0 . kt_r + QP_h[p] . k_ht`,
    /// ~20 M multiply-adds per prompt instead of 59 M.
    LowRank(LowRank<'a>),
}

/// Inputs of [`Scores::LowRank`].
pub(crate) struct LowRank<'a> {
    /// The prompt's projected keys `k` (7 x 128).
    pub k: &'a [f32],
    /// Layer 0's attention weights (stored 56 x 4096), norm statistics (see [`Side`]),
    /// token values (56 x 256).
    pub a0: &'a [f32],
    pub stats0: &'a [f32],
    pub vt0: &'a [f32],
    /// `(src + bo0) diag(w0) W_q^T` (image) and `pe W_q^T` (model), stored transposed
    /// (128 x 4096).
    pub qs: &'a [f32],
    pub qp: &'a [f32],
    /// Layer 0's `norm4` weight and bias.
    pub w0: &'a [f32],
    pub b0: &'a [f32],
}

/// Which image-to-token attention [`i2t_update`] runs, for the folded upscaling.
pub(crate) enum Side<'a> {
    /// Layer 0: `s_img` = src . W0' of the image ([`Fold::image_part`]); `y` is overwritten
    /// with `(keys1 + bo1) . W1`. The attention weights `a0` (stored 56 x 4096, rows (h, t))
    /// and the layer norm's means and 1/sigma per image token (`stats`, 4096 means then 4096
    /// inverses) are kept for [`t2i_layer1`].
    Layer0 {
        s_img: &'a [f32],
        /// The image tokens `src + bo0` (4096 x 256); `keys` need not be initialised.
        src_bo: &'a [f32],
        a0: &'a mut [f32],
        stats: &'a mut [f32],
    },
    /// Layer 1: `y` accumulates to `x1 . W1`; the layer norm's (mean, 1/sigma) per image
    /// token go to `stats` (4096 x 2).
    Layer1 { stats: &'a mut [f32] },
}

/// The first upscaling GEMM `keys2 . U` (4096 x 256 x 256 per prompt, a third of the
/// decoder's multiply-adds) folded through the two layer norms that produce `keys2`.
///
/// With `x0 = src + bo0 + A0 vt0` and `keys1 = norm0(x0)`, `x1 = keys1 + bo1 + A1 vt1` and
/// `keys2 = norm1(x1)` (A the 4096 x 56 attention weights, vt the 56 x 256 token values), a
/// layer norm `(x - mu) / sigma * w + b` followed by a matrix `U` is
/// `(x . diag(w) U - mu 1^T diag(w) U) / sigma + b U`: linear in x up to two per-row scalars.
/// So, with `W1 = diag(w1) U` and `W0' = diag(w0) W1`:
///
/// - `x0 . W0' = src . W0' + bo0 W0' + A0 (vt0 W0')`, where `src . W0'` is the same for all
///   prompts (computed once per image) and `vt0 W0'` is 56 x 256 x 256 per prompt;
/// - `(keys1 + bo1) . W1 = (x0 . W0' - mu0 1^T W0') / sigma0 + (b0 + bo1) W1`;
/// - `x1 . W1 = (keys1 + bo1) . W1 + A1 (vt1 W1)`;
/// - `keys2 . U = (x1 . W1 - mu1 1^T W1) / sigma1 + b1 U`.
///
/// The 4096 x 256 x 256 product becomes two 4096 x 56 x 256 products (116 M instead of 268 M
/// multiply-adds per prompt). The subtraction of `mu 1^T W` is the layer norm's own centring
/// moved after the product, so it loses accuracy only when a token's mean is large against
/// its spread (relative error ~1e-7 |mu| / sigma); the tests compare the result with
/// candle-transformers' decoder.
pub(crate) struct Fold {
    w0: Vec<f32>,
    c0: Vec<f32>,
    e0: Vec<f32>,
    f1: Vec<f32>,
    w1: Vec<f32>,
    c1: Vec<f32>,
    d1: Vec<f32>,
}

impl Fold {
    /// `u` (256 x 256) the first upscaling matrix; `n0`, `n1` the image-token layer norms of
    /// layers 0 and 1; `bo0`, `bo1` their image-to-token output biases.
    pub fn new(u: &[f32], n0: &Norm, n1: &Norm, bo0: &[f32], bo1: &[f32]) -> Self {
        let n = EMBED;
        let mut w1 = vec![0f32; n * n];
        let mut w0 = vec![0f32; n * n];
        for c in 0..n {
            for o in 0..n {
                w1[c * n + o] = n1.w[c] * u[c * n + o];
                w0[c * n + o] = n0.w[c] * w1[c * n + o];
            }
        }
        // Row vector times matrix in f64 (constants, computed once).
        let vm = |v: &dyn Fn(usize) -> f64, m: &[f32]| -> Vec<f32> {
            (0..n)
                .map(|o| (0..n).map(|c| v(c) * m[c * n + o] as f64).sum::<f64>() as f32)
                .collect()
        };
        Self {
            c0: vm(&|_| 1.0, &w0),
            e0: vm(&|c| bo0[c] as f64, &w0),
            f1: vm(&|c| n0.b[c] as f64 + bo1[c] as f64, &w1),
            c1: vm(&|_| 1.0, &w1),
            d1: vm(&|c| n1.b[c] as f64, u),
            w0,
            w1,
        }
    }

    /// `src . W0'` (4096 x 256) of one image, in fixed bands of rows (deterministic for any
    /// thread count).
    pub fn image_part(&self, src: &[f32]) -> Vec<f32> {
        rows_times(src, EMBED, &self.w0, EMBED)
    }
}

/// `a (n x k) . w (k x o)` for row-major `a`, `w`, in fixed bands of rows (deterministic for
/// any thread count).
pub(crate) fn rows_times(a: &[f32], k: usize, w: &[f32], o: usize) -> Vec<f32> {
    use rayon::prelude::*;
    let n = a.len() / k;
    let mut out = vec![0f32; n * o];
    out.par_chunks_mut(BAND * o)
        .zip(a.par_chunks(BAND * k))
        .for_each(|(d, a)| {
            let m = a.len() / k;
            mm((m, o, k), d, (o, false), a, (k, 1), w, (o, 1));
        });
    out
}

/// Token-to-image attention of one prompt with the key projection folded into `qt`
/// (R x 256, rows (h, t); R = 56 for all 7 tokens, fewer for a subset) and `qb` (R): `agg = softmax_p((qt . (keys + pe)^T + qb) / scale)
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
    let rows = qb.len();
    let s = &mut sc.s[..rows * TOKENS];
    mm(
        (rows, TOKENS, EMBED),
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
        (rows, EMBED, TOKENS),
        agg,
        (EMBED, false),
        s,
        (TOKENS, 1),
        keys,
        (EMBED, 1),
    );
}

/// Prompt-independent arrays of layer 1's token-to-image attention ([`t2i_layer1`]).
pub(crate) struct L1Image {
    /// `(src + bo0) . diag(w0) W_k^T` stored transposed (128 x 4096), and
    /// `(src + bo0) . diag(w0) W_v^T` (4096 x 128).
    pub ks: Vec<f32>,
    pub vs: Vec<f32>,
    /// `(src + bo0) . diag(w0) W_q^T` of layer 1's image-to-token attention, transposed.
    pub qs: Vec<f32>,
}

/// Model constants of [`t2i_layer1`].
pub(crate) struct L1Weights {
    /// `pe . W_k^T` and `pe . W_q^T` of the image-to-token attention, transposed (128 x 4096).
    pub kp: Vec<f32>,
    pub qp: Vec<f32>,
    /// `diag(w0) W_q^T` of the image-to-token attention (256 x 128).
    pub wq: Vec<f32>,
    /// `diag(w0) W_k^T`, `diag(w0) W_v^T` (256 x 128).
    pub wk: Vec<f32>,
    pub wv: Vec<f32>,
    /// `W_k w0`, `W_v w0`, `W_v b0 + b_v` (128 each).
    pub kw0: Vec<f32>,
    pub vw0: Vec<f32>,
    pub vb: Vec<f32>,
}

/// Layer 1's token-to-image attention of one prompt without its 4096 image tokens.
///
/// The image tokens are `keys1_p = inv0_p (x0_p - mu0_p) w0 + b0` (layer 0's `norm4`) with
/// `x0_p = src'_p + A0_p . vt0` (`src' = src + bo0`, `A0` the 4096 x 56 attention weights of
/// layer 0 and `vt0` its 56 x 256 token values): a shared part, scaled per token, plus a
/// rank-56 update. So the scores `q_ht . W_k,h (keys1_p + pe_p)` are
/// `inv0_p (q_ht . KS_h[p] + (G A0^T)[r, p] - mu0_p q_ht . (W_k w0)_h) + q_ht . KP_h[p]`
/// (+ a per-row constant, which the softmax over p ignores) with the image-side projections
/// `KS`, `KP` computed once ([`L1Image`]) and `G = (W_k^T q . w0) vt0^T` (56 x 56), and the
/// head values `W_v,h sum_p a_rp keys1_p + b_v` are
/// `sum_p a'_rp VS_h[p] + W_v,h (((a' A0) vt0) w0) - (sum_p a'_rp mu0_p) W_v,h w0 + W_v,h b0 + b_v`
/// with `a'_rp = a_rp inv0_p`. Per prompt this is ~38 M multiply-adds instead of the 117 M of
/// [`t2i_aggregate`] on explicit tokens. The layer norm's centring moves after the products,
/// as in [`Fold`].
///
/// `q` (7 x 128) the projected queries, `z` (56 x 256) rows `(W_k,h^T q_ht) w0`, `vt0`,
/// `a0`, `stats0` from layer 0; writes the head values (7 x 128, columns (h, j)) to `out`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn t2i_layer1_impl(
    q: &[f32],
    z: &[f32],
    vt0: &[f32],
    a0: &[f32],
    stats0: &[f32],
    im: &L1Image,
    w: &L1Weights,
    scale: f32,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    let inner = q.len() / NT;
    let hd = inner / HEADS;
    let s = &mut sc.s[..HT * TOKENS];
    let g = &mut sc.m[..HT * HT];
    // G = z vt0^T, then the scores' rank-56 part G A0^T.
    mm(
        (HT, HT, EMBED),
        g,
        (HT, false),
        z,
        (EMBED, 1),
        vt0,
        (1, EMBED),
    );
    mm(
        (HT, TOKENS, HT),
        s,
        (TOKENS, false),
        g,
        (HT, 1),
        a0,
        (TOKENS, 1),
    );
    let mut c = [0f32; HT];
    for h in 0..HEADS {
        for t in 0..NT {
            let qr = &q[t * inner + h * hd..t * inner + (h + 1) * hd];
            c[h * NT + t] = qr.iter().zip(&w.kw0[h * hd..]).map(|(a, b)| a * b).sum();
        }
        k7(
            &q[h * HD..],
            inner,
            &im.ks[h * HD * TOKENS..],
            TOKENS,
            &mut s[h * NT * TOKENS..],
            true,
        );
    }
    let (mu, iv) = stats0.split_at(TOKENS);
    for (row, &cr) in s.chunks_exact_mut(TOKENS).zip(&c) {
        for ((x, &m), &i) in row.iter_mut().zip(mu).zip(iv) {
            *x = i * (*x - m * cr);
        }
    }
    for h in 0..HEADS {
        k7(
            &q[h * HD..],
            inner,
            &w.kp[h * HD * TOKENS..],
            TOKENS,
            &mut s[h * NT * TOKENS..],
            true,
        );
    }
    let mut m = [0f32; HT];
    for (row, mr) in s.chunks_exact_mut(TOKENS).zip(m.iter_mut()) {
        softmax_scaled(row, scale);
        let mut acc = [0f32; 8];
        for ((ch, mc), ic) in row
            .chunks_exact_mut(8)
            .zip(mu.chunks_exact(8))
            .zip(iv.chunks_exact(8))
        {
            for i in 0..8 {
                ch[i] *= ic[i];
                acc[i] += ch[i] * mc[i];
            }
        }
        *mr = acc.iter().sum();
    }
    for h in 0..HEADS {
        mm(
            (NT, hd, TOKENS),
            &mut out[h * hd..],
            (inner, false),
            &s[h * NT * TOKENS..],
            (TOKENS, 1),
            &im.vs[h * hd..],
            (inner, 1),
        );
    }
    // H = a' A0 (56 x 56), X = H vt0 (56 x 256), then each row through its head's W_v w0.
    mm(
        (HT, HT, TOKENS),
        g,
        (HT, false),
        s,
        (TOKENS, 1),
        a0,
        (1, TOKENS),
    );
    let x = &mut sc.kpe[..HT * EMBED];
    mm(
        (HT, EMBED, HT),
        x,
        (EMBED, false),
        g,
        (HT, 1),
        vt0,
        (EMBED, 1),
    );
    for h in 0..HEADS {
        mm(
            (NT, hd, EMBED),
            &mut out[h * hd..],
            (inner, true),
            &x[h * NT * EMBED..],
            (EMBED, 1),
            &w.wv[h * hd..],
            (inner, 1),
        );
    }
    for (t, row) in out.chunks_exact_mut(inner).enumerate() {
        for (j, o) in row.iter_mut().enumerate() {
            *o += w.vb[j] - m[(j / hd) * NT + t] * w.vw0[j];
        }
    }
}

/// Layer 0's token-to-image attention of one prompt against the image's shared keys and
/// values: per head h, `out_h = softmax(q_h . k0_h^T / scale) . v0_h` with `q` (7 x 128) and
/// `v0` (4096 x 128) channel-last with columns (head, j), `k0t` the keys stored transposed
/// (128 x 4096), into `out` (7 x 128).
///
/// Why here and not in candle: the 7 x 4096 x 16 products per head are small, and candle's
/// softmax over the (8, B 7, 4096) scores with a library `exp` took ~190 ms of a 64-prompt
/// batch, a tenth of the decoder.
#[inline(always)]
fn t2i_shared_impl(
    q: &[f32],
    k0t: &[f32],
    v0: &[f32],
    scale: f32,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    let inner = q.len() / NT;
    let hd = inner / HEADS;
    let s = &mut sc.s[..NT * TOKENS];
    for h in 0..HEADS {
        k7(
            &q[h * HD..],
            inner,
            &k0t[h * HD * TOKENS..],
            TOKENS,
            s,
            false,
        );
        for row in s.chunks_exact_mut(TOKENS) {
            softmax_scaled(row, scale);
        }
        mm(
            (NT, hd, TOKENS),
            &mut out[h * hd..],
            (inner, false),
            s,
            (TOKENS, 1),
            &v0[h * hd..],
            (inner, 1),
        );
    }
}

/// Upscaling weights in GEMM form (see `decoder::convt_as_gemm`).
pub(crate) struct Upscale {
    /// (64), the first convolution's bias (the matrix itself is folded, see [`Fold`]).
    pub b1: Vec<f32>,
    pub ln: Norm,
    /// (64 x 4*32), columns (i2, j2, o).
    pub w2: Vec<f32>,
    /// (32), the second convolution's bias.
    pub b2: Vec<f32>,
}

/// The upscaling of one prompt: its final image tokens (given by their folded first GEMM `y`
/// and layer-norm `stats` from [`i2t_update`], see [`Fold`]) through both transposed
/// convolutions (GEMMs), layer norm, GELUs, and the hypernetwork product with
/// `hyper` (3 x 32), written as three 256 x 256 row-major masks into `out` (pixel shuffle
/// included). Bands of 256 grid pixels go from the first GEMM to the output without leaving
/// the cache.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn upscale_impl(
    y: &[f32],
    stats: &[f32],
    fold: &Fold,
    up: &Upscale,
    hyper: &[f32],
    g: Gelu,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    let (c1, c2) = (EMBED / 4, EMBED / 8);
    const P: usize = 256 * 256;
    for band in 0..TOKENS / BAND {
        // First GEMM from its fold: inv (y - mu c1) + d1, then its bias, layer norm, GELU.
        let rows = &y[band * BAND * EMBED..(band + 1) * BAND * EMBED];
        let mut tmp = [0f32; 64];
        for (pl, (yr, ur)) in rows
            .chunks_exact(EMBED)
            .zip(sc.u1.chunks_exact_mut(EMBED))
            .enumerate()
        {
            let p = band * BAND + pl;
            let (mu, inv) = (stats[2 * p], stats[2 * p + 1]);
            for (ij, (yq, uq)) in yr.chunks_exact(c1).zip(ur.chunks_exact_mut(c1)).enumerate() {
                let cs = &fold.c1[ij * c1..(ij + 1) * c1];
                let ds = &fold.d1[ij * c1..(ij + 1) * c1];
                for ((((t, &v), &c), &d), &b) in tmp.iter_mut().zip(yq).zip(cs).zip(ds).zip(&up.b1)
                {
                    *t = inv * (v - mu * c) + d + b;
                }
                up.ln.apply(&mut tmp[..c1]);
                gelu_slice(uq, &tmp[..c1], g);
            }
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
    out: &mut [f32],
    sc: &mut Scratch,
) {
    #[cfg(target_arch = "x86_64")]
    if g == Gelu::Erf && !portable_only() {
        if let Some(t) = grainbreak_volume::cpu::Avx2Fma::detect() {
            fma::upscale_erf(t, y, stats, fold, up, hyper, out, sc);
            return;
        }
    }
    upscale_portable(y, stats, fold, up, hyper, g, out, sc)
}

/// `GRAINBREAK_SAM_PORTABLE=1` keeps the portable loops (for A/B tests of the intrinsics).
fn portable_only() -> bool {
    static P: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *P.get_or_init(|| std::env::var_os("GRAINBREAK_SAM_PORTABLE").is_some())
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let q = rnd(NT * q_rs, 1.0, s);
        let kt = rnd(HD * ld, 1.0, s);
        let init = rnd(NT * ld, 1.0, s);
        for accumulate in [false, true] {
            let mut out = init.clone();
            k7(&q[16..], q_rs, &kt, ld, &mut out, accumulate);
            for t in 0..NT {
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
            for g in row.chunks_exact_mut(NT) {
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
            let sum: f32 = (0..NT).map(|t| a[(h * NT + t) * TOKENS + 5]).sum();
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
