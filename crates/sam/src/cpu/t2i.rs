//! Token-to-image attention of one prompt: against its own image tokens, against layer 0's
//! shared keys, and layer 1's from layer 0's low-rank form.

use super::{k7, Scratch};
use crate::consts::{EMBED, HD, HEADS, HT, N_TOK, TOKENS};
use crate::kernels::{mm, softmax_scaled};

/// Token-to-image attention of one prompt with the key projection folded into `qt`
/// (R x 256, rows (h, t); R = 56 for all 7 tokens, fewer for a subset) and `qb` (R): `agg = softmax_p((qt . (keys + pe)^T + qb) / scale)
/// . keys` (56 x 256); the value and output projections are applied by the caller on the
/// token side.
#[inline(always)]
pub(super) fn t2i_aggregate_impl(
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
pub(super) fn t2i_layer1_impl(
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
    let inner = q.len() / N_TOK;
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
        for t in 0..N_TOK {
            let qr = &q[t * inner + h * hd..t * inner + (h + 1) * hd];
            c[h * N_TOK + t] = qr.iter().zip(&w.kw0[h * hd..]).map(|(a, b)| a * b).sum();
        }
        k7(
            &q[h * HD..],
            inner,
            &im.ks[h * HD * TOKENS..],
            TOKENS,
            &mut s[h * N_TOK * TOKENS..],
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
            &mut s[h * N_TOK * TOKENS..],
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
            (N_TOK, hd, TOKENS),
            &mut out[h * hd..],
            (inner, false),
            &s[h * N_TOK * TOKENS..],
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
            (N_TOK, hd, EMBED),
            &mut out[h * hd..],
            (inner, true),
            &x[h * N_TOK * EMBED..],
            (EMBED, 1),
            &w.wv[h * hd..],
            (inner, 1),
        );
    }
    for (t, row) in out.chunks_exact_mut(inner).enumerate() {
        for (j, o) in row.iter_mut().enumerate() {
            *o += w.vb[j] - m[(j / hd) * N_TOK + t] * w.vw0[j];
        }
    }
}

/// Layer 0's token-to-image attention of one prompt against the image's shared keys and
/// values: per head h, `out_h = softmax(q_h . k0_h^T / scale) . v0_h` with `q` (7 x 128) and
/// `v0` (4096 x 128) channel-last with columns (head, j), `k0t` the keys stored transposed
/// (128 x 4096), into `out` (7 x 128).
///
/// Why here and not in candle: the 7 x 4096 x 16 products per head are small, and candle's
/// softmax over the (8, B 7, 4096) scores calls a library `exp` per element and materialises
/// the scores (see docs/decisions.md, "Measurements behind code choices").
#[inline(always)]
pub(super) fn t2i_shared_impl(
    q: &[f32],
    k0t: &[f32],
    v0: &[f32],
    scale: f32,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    let inner = q.len() / N_TOK;
    let hd = inner / HEADS;
    let s = &mut sc.s[..N_TOK * TOKENS];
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
            (N_TOK, hd, TOKENS),
            &mut out[h * hd..],
            (inner, false),
            s,
            (TOKENS, 1),
            &v0[h * hd..],
            (inner, 1),
        );
    }
}
