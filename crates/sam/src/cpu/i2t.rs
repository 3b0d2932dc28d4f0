//! Image-to-token attention of one prompt on its 4096 image tokens, updated in place, with
//! the layer norm and the first upscaling GEMM folded into the same pass.

use super::{k7, softmax7, Fold, Norm, Scratch};
use crate::consts::{EMBED, HD, HEADS, HT, N_TOK, TOKENS};
use crate::kernels::{dot8, mm, sum8};

/// Image-to-token attention of one prompt applied to its image tokens in place:
/// `keys <- norm(keys + softmax_t(q_img . kt / scale) . vt + bo)`, with the query projection
/// already folded into `kt` (56 x `kdim`, rows (h, t)), `kb` (56) its bias term, and the value
/// and output projections into `vt` (56 x 256).
///
/// `scores`: how the 4096 x 56 scores are formed, see [`Scores`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn i2t_update_impl(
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
                    &mut s[h * N_TOK * TOKENS..],
                    false,
                );
            }
        }
        Scores::LowRank(l) => {
            let inner = l.k.len() / N_TOK;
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
                    &mut s[h * N_TOK * TOKENS..],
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
                    &mut s[h * N_TOK * TOKENS..],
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
