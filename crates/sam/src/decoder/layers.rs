//! The attention algebra of the decoder on tensors: the reassociated cross attentions
//! (projections moved to the 7-token side) and the plain attention of the token side.

use super::weights::Attn;
use super::{CResult, Gelu};
use crate::consts::{EMBED, HEADS};
use candle_core::Tensor;

pub(super) fn gelu(x: &Tensor, g: Gelu) -> CResult<Tensor> {
    match g {
        Gelu::Erf => x.gelu_erf(),
        Gelu::Tanh => x.gelu(),
    }
}

/// `x` (B, H, N, d) times a per-head matrix `w` (H, d, e) -> (B, H, N, e), as one batched
/// product over heads with the prompts stacked as rows (no broadcast copies of `w`).
pub(super) fn per_head(x: &Tensor, w: &Tensor) -> CResult<Tensor> {
    let (b, h, n, d) = x.dims4()?;
    let e = w.dim(2)?;
    x.permute((1, 0, 2, 3))?
        .reshape((h, b * n, d))?
        .matmul(w)?
        .reshape((h, b, n, e))?
        .permute((1, 0, 2, 3))?
        .contiguous()
}

/// Token-to-image attention with the key and value projections moved to the 7 token side:
/// `q_h . (W_k,h x + b_k,h) = (W_k,h^T q_h) . x + q_h . b_k,h` and, since the attention
/// weights sum to 1, `sum_p a_p (W_v,h x_p + b_v,h) = W_v,h (sum_p a_p x_p) + b_v,h`. This
/// skips projecting the 4096 image tokens (2 x 4096 x 256 x 128 multiply-adds per prompt) for
/// 2 x 56 x 4096 x 256. `q_tok` (B, 7, 256) before projection, `k_img`, `v_img` (B, 4096, 256).
pub(super) fn t2i_reassoc(
    at: &Attn,
    q_tok: &Tensor,
    k_img: &Tensor,
    v_img: &Tensor,
) -> CResult<Tensor> {
    let (qt, qb) = t2i_tokens(at, q_tok)?;
    let s = (qt.matmul(&k_img.t()?)?.broadcast_add(&qb)? / at.scale())?; // (B, 56, 4096)
    let a = candle_nn::ops::softmax_last_dim(&s)?;
    t2i_finish(at, &a.matmul(v_img)?)
}

/// The token side of [`t2i_reassoc`] before the image: the query-folded keys
/// `qt` (B, 56, 256), rows (head, token), and their bias terms `qb` (B, 56, 1).
pub(super) fn t2i_tokens(at: &Attn, q_tok: &Tensor) -> CResult<(Tensor, Tensor)> {
    let (b, nt, _) = q_tok.dims3()?;
    let qh = split_heads(&at.q.fwd(q_tok)?)?; // (B, H, 7, d)
    let qt = per_head(&qh, &at.wk_h)?.reshape((b, HEADS * nt, EMBED))?;
    let qb = per_head(&qh, &at.bk_h)?.reshape((b, HEADS * nt, 1))?;
    Ok((qt, qb))
}

/// The token side of [`t2i_reassoc`] after the image: the attention-weighted image tokens
/// `agg` (B, 56, 256) through the per-head value projection and the output projection.
pub(super) fn t2i_finish(at: &Attn, agg: &Tensor) -> CResult<Tensor> {
    let (b, rows, _) = agg.dims3()?;
    let agg = agg.reshape((b, HEADS, rows / HEADS, EMBED))?;
    let o = per_head(&agg, &at.wv_ht)?.broadcast_add(&at.bv_h)?; // (B, H, 7, d)
    at.o.fwd(&merge_heads(&o)?)
}

/// Image-to-token attention with the query and output projections moved to the token side:
/// scores `(W_q,h x + b_q,h) . k_h = x . (W_q,h^T k_h) + b_q,h . k_h`, output
/// `sum_h W_o,h sum_t a_ht v_ht + b_o = sum_(h,t) a_ht (W_o,h v_ht) + b_o`. `q_img`
/// (B, 4096, 256) before projection; `k_tok`, `v_tok` (B, 7, 256) before projection.
pub(super) fn i2t_reassoc(
    at: &Attn,
    q_img: &Tensor,
    k_tok: &Tensor,
    v_tok: &Tensor,
) -> CResult<Tensor> {
    let (b, np, _) = q_img.dims3()?;
    let nt = k_tok.dim(1)?;
    let (kt, kb) = i2t_keys(at, &at.k.fwd(k_tok)?)?;
    let kb = kb.reshape((b, 1, HEADS * nt))?;
    let s = (q_img.matmul(&kt.t()?)?.broadcast_add(&kb)? / at.scale())?; // (B, 4096, 56)
    let a = candle_nn::ops::softmax_last_dim(&s.reshape((b, np, HEADS, nt))?)?;
    i2t_output(at, &a.reshape((b, np, HEADS * nt))?, v_tok)
}

/// The token side of [`i2t_reassoc`]'s scores from the projected keys `k` (B, 7, 128): keys
/// with the query projection folded in, `kt` (B, 56, 256), rows (head, token), and the bias
/// terms `kb` (B, 56).
pub(super) fn i2t_keys(at: &Attn, k: &Tensor) -> CResult<(Tensor, Tensor)> {
    let (b, nt, _) = k.dims3()?;
    let kh = split_heads(k)?; // (B, H, 7, d)
    let kt = per_head(&kh, &at.wq_h)?.reshape((b, HEADS * nt, EMBED))?;
    let kb = per_head(&kh, &at.bq_h)?.reshape((b, HEADS * nt))?;
    Ok((kt, kb))
}

/// The tokens' values with the output projection folded in, `W_o,h v_ht` (B, 56, 256).
pub(super) fn i2t_values(at: &Attn, v_tok: &Tensor) -> CResult<Tensor> {
    let (b, nt, _) = v_tok.dims3()?;
    let vh = split_heads(&at.v.fwd(v_tok)?)?; // (B, H, 7, d)
    per_head(&vh, &at.wo_ht)?.reshape((b, HEADS * nt, EMBED))
}

/// `sum_(h,t) a[b, p, (h, t)] (W_o,h v_ht) + b_o` for attention weights `a` (B, P, H 7).
pub(super) fn i2t_output(at: &Attn, a: &Tensor, v_tok: &Tensor) -> CResult<Tensor> {
    a.matmul(&i2t_values(at, v_tok)?)?.broadcast_add(&at.o.b)
}

/// (B, N, C) -> (B, H, N, C / H).
pub(super) fn split_heads(x: &Tensor) -> CResult<Tensor> {
    let (b, n, c) = x.dims3()?;
    x.reshape((b, n, HEADS, c / HEADS))?
        .transpose(1, 2)?
        .contiguous()
}

/// (B, H, N, d) -> (B, N, H d).
pub(super) fn merge_heads(x: &Tensor) -> CResult<Tensor> {
    let (b, h, n, d) = x.dims4()?;
    x.transpose(1, 2)?.reshape((b, n, h * d))
}

/// softmax(q k^T / sqrt d) v on already projected, head-split (B, H, N, d) tensors.
pub(super) fn attend(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64) -> CResult<Tensor> {
    let a = (q.matmul(&k.t()?)? / scale)?;
    candle_nn::ops::softmax_last_dim(&a)?.matmul(v)
}

/// Full attention of one batch: inputs (B, N, 256) before projection.
pub(super) fn attention(at: &Attn, q: &Tensor, k: &Tensor, v: &Tensor) -> CResult<Tensor> {
    let q = split_heads(&at.q.fwd(q)?)?;
    let k = split_heads(&at.k.fwd(k)?)?;
    let v = split_heads(&at.v.fwd(v)?)?;
    at.o.fwd(&merge_heads(&attend(&q, &k, &v, at.scale())?)?)
}
