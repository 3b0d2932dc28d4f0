//! SAM's prompt encoder and mask decoder for batches of single-point prompts on one cached
//! image embedding, computed without repeating the embedding per prompt.
//!
//! The network is exactly the reference's (`segment_anything/modeling/{prompt_encoder,
//! mask_decoder, transformer}.py`, same tensor names, loaded from the same checkpoint); only
//! the order of the arithmetic differs from candle-transformers' stock path, which repeats
//! the 256 x 64 x 64 embedding and its positional encoding for each of the 64 prompts of a
//! batch and runs the transposed convolutions with a direct kernel:
//!
//! 1. **Shared first layer.** Before the first image-to-token attention every prompt sees the
//!    same image tokens `src = embedding + no_mask_embed`, so the first layer's image-side
//!    projections (the keys and values of the token-to-image attention, the queries of the
//!    image-to-token attention) are computed once per image ([`ImageCache`]), not per prompt.
//!    Token-to-image attention of all prompts then is one matrix product per head with the
//!    prompts stacked as rows; image-to-token attention stacks the prompts' 7 keys as columns
//!    and normalises the softmax per prompt. The image tokens differ per prompt only after
//!    that attention, which is where the batch is materialised (as the reference does).
//! 2. **Transposed convolutions as matrix products.** The upscaling convolutions have kernel 2
//!    and stride 2, so their output windows do not overlap: `out[o, 2y+i, 2x+j] = b[o] +
//!    sum_c in[c, y, x] W[c, o, i, j]`, i.e. one GEMM `(pixels x C) @ (C x 4 O)` on
//!    channel-last data followed by a pixel shuffle. The channel-last layout is what the
//!    transformer produces, LayerNorm2d becomes a last-axis layer norm, and the pixel shuffle
//!    of both convolutions is deferred to the three final 256 x 256 mask maps (the hypernetwork
//!    product is per pixel, so it commutes with the permutation).
//! 3. **Projections moved to the token side.** In every cross attention one side has 7 tokens
//!    and the other 4096 image tokens; the projections of the image side are folded into the
//!    token side by associativity (`q . (W x + b) = (W^T q) . x + q . b`, and the value/output
//!    projections commute with the attention-weighted sum because the weights sum to 1), which
//!    replaces seven 4096 x 256 x 128 projections per prompt (layer 0: output; layer 1: keys,
//!    values, queries, output; final: keys, values) by seven 4096 x 256 x 56 products. With
//!    2 this cuts the decoder from about 1.34 to 0.82 G multiply-adds per prompt (the rest is
//!    the two upscaling convolutions).
//! 4. Only the three multimask outputs are computed (the reference drops mask 0 after
//!    computing it), and the final token-to-image attention only for the 4 tokens read after
//!    it (the IoU token and mask tokens 1-3; each query's attention is independent).
//! 5. **Layer 1 from layer 0's low-rank form** (CPU path, [`crate::cpu::t2i_layer1`] and
//!    [`crate::cpu::Scores::LowRank`]). Layer 1's image tokens are
//!    `keys1_p = inv0_p (src'_p + A0_p vt0 - mu0_p) w0 + b0`: the image's shared tokens
//!    scaled per token plus a rank-56 update (layer 0's 4096 x 56 attention weights times
//!    its 56 token values). Every product of a prompt-side vector with them splits into a
//!    product with a per-image projection of `src'` (computed once per image) and a
//!    56 x 56 one with `A0`, so layer 1's token-to-image attention and its image-to-token
//!    scores never touch the prompt's explicit image tokens: ~38 instead of 117 M and ~20
//!    instead of 59 M multiply-adds per prompt. Like (2)'s fold, the layer norm's centring
//!    then happens after the products.
//!
//! With all of it about 0.54 G multiply-adds per prompt remain (0.82 G with 1-3 only, 0.67 G with
//! the CPU path's folded upscaling, `crate::cpu::Fold`), most in
//! the products with the 4096 x 56 attention weights that build the explicit image tokens and
//! the folded upscaling input, and in the second upscaling convolution.
//!
//! GELU: the reference uses `nn.GELU()` (exact, erf); candle-transformers' decoder uses the
//! tanh approximation. [`Gelu::Erf`] is the default (faithful to the reference); [`Gelu::Tanh`]
//! reproduces candle's stock decoder, which the tests compare against.

use candle_core::{DType, Module, Tensor, D};
use candle_nn::{LayerNorm, VarBuilder};

type CResult<T> = candle_core::Result<T>;

/// Transformer width of the prompt side (all SAM variants).
pub const EMBED: usize = 256;
/// Side of the image-embedding grid.
pub const GRID: usize = 64;
const TOKENS: usize = GRID * GRID;
const HEADS: usize = 8;
const N_MASK_TOKENS: usize = 4;
/// Output tokens (IoU + 4 masks) + point + padding point.
const N_TOK: usize = 1 + N_MASK_TOKENS + 2;

/// Which GELU the upscaling uses (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Gelu {
    /// `0.5 x (1 + erf(x / sqrt 2))`, PyTorch's `nn.GELU()` default used by the reference.
    Erf,
    /// The tanh approximation, as candle-transformers' `MaskDecoder`.
    Tanh,
}

fn gelu(x: &Tensor, g: Gelu) -> CResult<Tensor> {
    match g {
        Gelu::Erf => x.gelu_erf(),
        Gelu::Tanh => x.gelu(),
    }
}

/// A linear layer applied to the last axis of any-rank input.
struct Lin {
    wt: Tensor,
    b: Tensor,
}

impl Lin {
    fn new(vb: VarBuilder, inp: usize, out: usize) -> CResult<Self> {
        let w = vb.get((out, inp), "weight")?;
        let b = vb.get(out, "bias")?;
        Ok(Self {
            wt: w.t()?.contiguous()?,
            b,
        })
    }
    fn fwd(&self, x: &Tensor) -> CResult<Tensor> {
        let mut dims = x.dims().to_vec();
        let inp = *dims.last().unwrap();
        let n = x.elem_count() / inp.max(1);
        let y = x
            .reshape((n, inp))?
            .matmul(&self.wt)?
            .broadcast_add(&self.b)?;
        *dims.last_mut().unwrap() = self.wt.dim(1)?;
        y.reshape(dims)
    }
}

/// The reference `MLP` (linear layers with ReLU between them).
struct Mlp(Vec<Lin>);

impl Mlp {
    fn new(vb: VarBuilder, inp: usize, hidden: usize, out: usize, n: usize) -> CResult<Self> {
        let vb = vb.pp("layers");
        let mut v = Vec::with_capacity(n);
        for i in 0..n {
            let a = if i == 0 { inp } else { hidden };
            let b = if i + 1 == n { out } else { hidden };
            v.push(Lin::new(vb.pp(i), a, b)?);
        }
        Ok(Self(v))
    }
    fn fwd(&self, x: &Tensor) -> CResult<Tensor> {
        let mut x = x.clone();
        for (i, l) in self.0.iter().enumerate() {
            x = l.fwd(&x)?;
            if i + 1 < self.0.len() {
                x = x.relu()?;
            }
        }
        Ok(x)
    }
}

/// The reference `Attention` (q/k/v/out projections, `downsample_rate` on the inner width).
struct Attn {
    q: Lin,
    k: Lin,
    v: Lin,
    o: Lin,
    inner: usize,
    /// Per-head views of the projections for the reassociated cross attentions:
    /// `wq_h`, `wk_h` (H, d, 256) = W reshaped; `bq_h`, `bk_h` (H, d, 1);
    /// `wv_ht` (H, 256, d) = per-head W_v transposed, `bv_h` (H, 1, d);
    /// `wo_ht` (H, d, 256) = per-head columns of W_out, transposed.
    wq_h: Tensor,
    bq_h: Tensor,
    wk_h: Tensor,
    bk_h: Tensor,
    wv_ht: Tensor,
    bv_h: Tensor,
    wo_ht: Tensor,
}

impl Attn {
    fn new(vb: VarBuilder, downsample: usize) -> CResult<Self> {
        let inner = EMBED / downsample;
        let hd = inner / HEADS;
        let q = Lin::new(vb.pp("q_proj"), EMBED, inner)?;
        let k = Lin::new(vb.pp("k_proj"), EMBED, inner)?;
        let v = Lin::new(vb.pp("v_proj"), EMBED, inner)?;
        let o = Lin::new(vb.pp("out_proj"), inner, EMBED)?;
        // Lin stores W^T (in, out): W = wt^T (out = H d, in = 256).
        let heads_of =
            |l: &Lin| -> CResult<Tensor> { l.wt.t()?.reshape((HEADS, hd, EMBED))?.contiguous() };
        Ok(Self {
            wq_h: heads_of(&q)?,
            bq_h: q.b.reshape((HEADS, hd, 1))?,
            wk_h: heads_of(&k)?,
            bk_h: k.b.reshape((HEADS, hd, 1))?,
            wv_ht: heads_of(&v)?.transpose(1, 2)?.contiguous()?,
            bv_h: v.b.reshape((HEADS, 1, hd))?,
            // W_out (256, H d): column h d + j is row (h, j) of wt = W_out^T (H d, 256).
            wo_ht: o.wt.reshape((HEADS, hd, EMBED))?.contiguous()?,
            q,
            k,
            v,
            o,
            inner,
        })
    }
    fn hd(&self) -> usize {
        self.inner / HEADS
    }
    fn scale(&self) -> f64 {
        (self.hd() as f64).sqrt()
    }
}

/// `x` (B, H, N, d) times a per-head matrix `w` (H, d, e) -> (B, H, N, e), as one batched
/// product over heads with the prompts stacked as rows (no broadcast copies of `w`).
fn per_head(x: &Tensor, w: &Tensor) -> CResult<Tensor> {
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
fn t2i_reassoc(at: &Attn, q_tok: &Tensor, k_img: &Tensor, v_img: &Tensor) -> CResult<Tensor> {
    let (qt, qb) = t2i_tokens(at, q_tok)?;
    let s = (qt.matmul(&k_img.t()?)?.broadcast_add(&qb)? / at.scale())?; // (B, 56, 4096)
    let a = candle_nn::ops::softmax_last_dim(&s)?;
    t2i_finish(at, &a.matmul(v_img)?)
}

/// The token side of [`t2i_reassoc`] before the image: the query-folded keys
/// `qt` (B, 56, 256), rows (head, token), and their bias terms `qb` (B, 56, 1).
fn t2i_tokens(at: &Attn, q_tok: &Tensor) -> CResult<(Tensor, Tensor)> {
    let (b, nt, _) = q_tok.dims3()?;
    let qh = split_heads(&at.q.fwd(q_tok)?)?; // (B, H, 7, d)
    let qt = per_head(&qh, &at.wk_h)?.reshape((b, HEADS * nt, EMBED))?;
    let qb = per_head(&qh, &at.bk_h)?.reshape((b, HEADS * nt, 1))?;
    Ok((qt, qb))
}

/// The token side of [`t2i_reassoc`] after the image: the attention-weighted image tokens
/// `agg` (B, 56, 256) through the per-head value projection and the output projection.
fn t2i_finish(at: &Attn, agg: &Tensor) -> CResult<Tensor> {
    let (b, rows, _) = agg.dims3()?;
    let agg = agg.reshape((b, HEADS, rows / HEADS, EMBED))?;
    let o = per_head(&agg, &at.wv_ht)?.broadcast_add(&at.bv_h)?; // (B, H, 7, d)
    at.o.fwd(&merge_heads(&o)?)
}

/// Image-to-token attention with the query and output projections moved to the token side:
/// scores `(W_q,h x + b_q,h) . k_h = x . (W_q,h^T k_h) + b_q,h . k_h`, output
/// `sum_h W_o,h sum_t a_ht v_ht + b_o = sum_(h,t) a_ht (W_o,h v_ht) + b_o`. `q_img`
/// (B, 4096, 256) before projection; `k_tok`, `v_tok` (B, 7, 256) before projection.
fn i2t_reassoc(at: &Attn, q_img: &Tensor, k_tok: &Tensor, v_tok: &Tensor) -> CResult<Tensor> {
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
fn i2t_keys(at: &Attn, k: &Tensor) -> CResult<(Tensor, Tensor)> {
    let (b, nt, _) = k.dims3()?;
    let kh = split_heads(k)?; // (B, H, 7, d)
    let kt = per_head(&kh, &at.wq_h)?.reshape((b, HEADS * nt, EMBED))?;
    let kb = per_head(&kh, &at.bq_h)?.reshape((b, HEADS * nt))?;
    Ok((kt, kb))
}

/// The tokens' values with the output projection folded in, `W_o,h v_ht` (B, 56, 256).
fn i2t_values(at: &Attn, v_tok: &Tensor) -> CResult<Tensor> {
    let (b, nt, _) = v_tok.dims3()?;
    let vh = split_heads(&at.v.fwd(v_tok)?)?; // (B, H, 7, d)
    per_head(&vh, &at.wo_ht)?.reshape((b, HEADS * nt, EMBED))
}

/// `sum_(h,t) a[b, p, (h, t)] (W_o,h v_ht) + b_o` for attention weights `a` (B, P, H 7).
fn i2t_output(at: &Attn, a: &Tensor, v_tok: &Tensor) -> CResult<Tensor> {
    a.matmul(&i2t_values(at, v_tok)?)?.broadcast_add(&at.o.b)
}

/// (B, N, C) -> (B, H, N, C / H).
fn split_heads(x: &Tensor) -> CResult<Tensor> {
    let (b, n, c) = x.dims3()?;
    x.reshape((b, n, HEADS, c / HEADS))?
        .transpose(1, 2)?
        .contiguous()
}

/// (B, H, N, d) -> (B, N, H d).
fn merge_heads(x: &Tensor) -> CResult<Tensor> {
    let (b, h, n, d) = x.dims4()?;
    x.transpose(1, 2)?.reshape((b, n, h * d))
}

/// softmax(q k^T / sqrt d) v on already projected, head-split (B, H, N, d) tensors.
fn attend(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64) -> CResult<Tensor> {
    let a = (q.matmul(&k.t()?)? / scale)?;
    candle_nn::ops::softmax_last_dim(&a)?.matmul(v)
}

/// Full attention of one batch: inputs (B, N, 256) before projection.
fn attention(at: &Attn, q: &Tensor, k: &Tensor, v: &Tensor) -> CResult<Tensor> {
    let q = split_heads(&at.q.fwd(q)?)?;
    let k = split_heads(&at.k.fwd(k)?)?;
    let v = split_heads(&at.v.fwd(v)?)?;
    at.o.fwd(&merge_heads(&attend(&q, &k, &v, at.scale())?)?)
}

struct Block {
    self_attn: Attn,
    norm1: LayerNorm,
    t2i: Attn,
    norm2: LayerNorm,
    lin1: Lin,
    lin2: Lin,
    norm3: LayerNorm,
    i2t: Attn,
    norm4: LayerNorm,
}

impl Block {
    fn new(vb: VarBuilder) -> CResult<Self> {
        let ln = |n: &str| candle_nn::layer_norm(EMBED, 1e-5, vb.pp(n));
        Ok(Self {
            self_attn: Attn::new(vb.pp("self_attn"), 1)?,
            norm1: ln("norm1")?,
            t2i: Attn::new(vb.pp("cross_attn_token_to_image"), 2)?,
            norm2: ln("norm2")?,
            lin1: Lin::new(vb.pp("mlp.lin1"), EMBED, 2048)?,
            lin2: Lin::new(vb.pp("mlp.lin2"), 2048, EMBED)?,
            norm3: ln("norm3")?,
            i2t: Attn::new(vb.pp("cross_attn_image_to_token"), 2)?,
            norm4: ln("norm4")?,
        })
    }
    fn mlp(&self, q: &Tensor) -> CResult<Tensor> {
        let m = self.lin2.fwd(&self.lin1.fwd(q)?.relu()?)?;
        self.norm3.forward(&(q + m)?)
    }
}

/// Everything of one image that does not depend on the prompt.
pub struct ImageCache {
    /// Image tokens `embedding + no_mask_embed`, (1, 4096, 256).
    src: Tensor,
    /// First layer, token-to-image keys and values, (8, 4096, 16) each.
    k0: Tensor,
    v0: Tensor,
    /// First layer, image-to-token queries, (8, 4096, 16).
    q0: Tensor,
    /// The same on the CPU as plain buffers for [`crate::cpu`].
    cpu: Option<CpuImage>,
}

/// See [`ImageCache::cpu`].
struct CpuImage {
    /// Image tokens plus layer 0's image-to-token output bias, `src + bo0` (4096 x 256).
    src_bo: Vec<f32>,
    /// First layer image-to-token queries and token-to-image keys, stored transposed
    /// (128 x 4096, rows (head, j)); token-to-image values channel-last (4096 x 128).
    q0: Vec<f32>,
    k0: Vec<f32>,
    v0: Vec<f32>,
    /// Second layer token-to-image projections of the shared image part.
    l1: crate::cpu::L1Image,
    /// `src . W0'` of the folded upscaling ([`crate::cpu::Fold`]).
    s_img: Vec<f32>,
}

/// Prompt encoder + mask decoder weights (about 4 M parameters for every variant).
pub struct FastDecoder {
    gauss: Tensor,
    point_pos: Tensor,
    not_a_point: Tensor,
    no_mask: Tensor,
    out_tokens: Tensor,
    layers: [Block; 2],
    final_attn: Attn,
    norm_final: LayerNorm,
    up1_w: Tensor,
    up1_b: Tensor,
    up_ln: LayerNorm,
    up2_w: Tensor,
    up2_b: Tensor,
    hyper: Vec<Mlp>,
    iou_head: Mlp,
    /// Dense positional encoding of the 64 x 64 grid, channel-last (1, 4096, 256).
    pe: Tensor,
    pub gelu: Gelu,
    /// Plain-buffer copies of the weights the CPU image-side path ([`crate::cpu`]) uses.
    cpu: CpuWeights,
}

/// See [`FastDecoder::cpu`].
struct CpuWeights {
    pe: Vec<f32>,
    /// `norm4` of layers 0 and 1 (the image tokens' layer norms).
    norm4: [crate::cpu::Norm; 2],
    /// Output-projection biases of the image-to-token attentions of layers 0 and 1.
    i2t_bo: [Vec<f32>; 2],
    up: crate::cpu::Upscale,
    fold: crate::cpu::Fold,
    l1: crate::cpu::L1Weights,
    /// `norm4` weight of layer 0 as a (256) tensor.
    w0: Tensor,
}

fn tvec(t: &Tensor) -> CResult<Vec<f32>> {
    t.to_dtype(DType::F32)?
        .to_device(&candle_core::Device::Cpu)?
        .flatten_all()?
        .to_vec1::<f32>()
}

/// Transposed-convolution weight (C, O, 2, 2) -> GEMM matrix (C, 4 O) with columns (i, j, o),
/// and the bias repeated for the 4 positions.
fn convt_as_gemm(vb: VarBuilder, c: usize, o: usize) -> CResult<(Tensor, Tensor)> {
    let w = vb.get((c, o, 2, 2), "weight")?;
    let b = vb.get(o, "bias")?;
    let wm = w.permute((0, 2, 3, 1))?.reshape((c, 4 * o))?.contiguous()?;
    let bt = Tensor::cat(&[&b, &b, &b, &b], 0)?;
    Ok((wm, bt))
}

/// The reference `PositionEmbeddingRandom._pe_encoding` of points already normalised to
/// [0, 1]: `[sin(2 pi (2c - 1) G), cos(...)]`, (N, 2) -> (N, 256).
fn pe_encoding(coords: &Tensor, gauss: &Tensor) -> CResult<Tensor> {
    let c = coords.affine(2., -1.)?.matmul(gauss)?;
    let c = (c * (2. * std::f64::consts::PI))?;
    Tensor::cat(&[c.sin()?, c.cos()?], D::Minus1)
}

impl FastDecoder {
    /// Loads the prompt encoder and mask decoder from a SAM state dict (`vb` at its root).
    pub fn new(vb: VarBuilder) -> CResult<Self> {
        let pv = vb.pp("prompt_encoder");
        let mv = vb.pp("mask_decoder");
        let dev = vb.device().clone();
        let gauss = pv.get(
            (2, EMBED / 2),
            "pe_layer.positional_encoding_gaussian_matrix",
        )?;
        let emb = |v: VarBuilder, n: usize| v.get((n, EMBED), "weight");
        let point_pos = emb(pv.pp("point_embeddings.1"), 1)?;
        // The other point embeddings (negative points, box corners) are not used by
        // single positive point prompts but belong to the layout: check they are there.
        for i in [0, 2, 3] {
            emb(pv.pp(format!("point_embeddings.{i}")), 1)?;
        }
        let not_a_point = emb(pv.pp("not_a_point_embed"), 1)?;
        let no_mask = emb(pv.pp("no_mask_embed"), 1)?;
        let iou_token = emb(mv.pp("iou_token"), 1)?;
        let mask_tokens = emb(mv.pp("mask_tokens"), N_MASK_TOKENS)?;
        let out_tokens = Tensor::cat(&[&iou_token, &mask_tokens], 0)?;
        let tv = mv.pp("transformer");
        let layers = [
            Block::new(tv.pp("layers.0"))?,
            Block::new(tv.pp("layers.1"))?,
        ];
        let final_attn = Attn::new(tv.pp("final_attn_token_to_image"), 2)?;
        let norm_final = candle_nn::layer_norm(EMBED, 1e-5, tv.pp("norm_final_attn"))?;
        let (up1_w, up1_b) = convt_as_gemm(mv.pp("output_upscaling.0"), EMBED, EMBED / 4)?;
        let up_ln = candle_nn::layer_norm(EMBED / 4, 1e-6, mv.pp("output_upscaling.1"))?;
        let ln_vec = |n: &str| -> CResult<Vec<f32>> {
            mv.pp("output_upscaling.1")
                .get(EMBED / 4, n)?
                .to_dtype(DType::F32)?
                .to_device(&candle_core::Device::Cpu)?
                .to_vec1::<f32>()
        };
        let (up_ln_w, up_ln_b) = (ln_vec("weight")?, ln_vec("bias")?);
        let (up2_w, up2_b) = convt_as_gemm(mv.pp("output_upscaling.3"), EMBED / 4, EMBED / 8)?;
        let hv = mv.pp("output_hypernetworks_mlps");
        let mut hyper = Vec::new();
        for i in 0..N_MASK_TOKENS {
            hyper.push(Mlp::new(hv.pp(i), EMBED, EMBED, EMBED / 8, 3)?);
        }
        let iou_head = Mlp::new(mv.pp("iou_prediction_head"), EMBED, 256, N_MASK_TOKENS, 3)?;
        // Dense PE: cell centres ((x + 0.5) / 64, (y + 0.5) / 64), row-major (y, x).
        let mut xy = Vec::with_capacity(TOKENS * 2);
        for y in 0..GRID {
            for x in 0..GRID {
                xy.push((x as f32 + 0.5) / GRID as f32);
                xy.push((y as f32 + 0.5) / GRID as f32);
            }
        }
        let coords = Tensor::from_vec(xy, (TOKENS, 2), &dev)?;
        let pe = pe_encoding(&coords, &gauss)?.unsqueeze(0)?;
        let norm_vecs = |v: VarBuilder, n: usize, eps: f32| -> CResult<crate::cpu::Norm> {
            Ok(crate::cpu::Norm {
                w: tvec(&v.get(n, "weight")?)?,
                b: tvec(&v.get(n, "bias")?)?,
                eps,
            })
        };
        let norm4 = [
            norm_vecs(tv.pp("layers.0.norm4"), EMBED, 1e-5)?,
            norm_vecs(tv.pp("layers.1.norm4"), EMBED, 1e-5)?,
        ];
        let i2t_bo = [tvec(&layers[0].i2t.o.b)?, tvec(&layers[1].i2t.o.b)?];
        let fold =
            crate::cpu::Fold::new(&tvec(&up1_w)?, &norm4[0], &norm4[1], &i2t_bo[0], &i2t_bo[1]);
        // (4096 x c) -> (c x 4096)
        let tr = |a: &[f32], c: usize| crate::cpu::transpose(a, TOKENS, c);
        let l1 = {
            let t = &layers[1].t2i;
            let (w0, b0) = (&norm4[0].w, &norm4[0].b);
            let (wk, wv, bv) = (tvec(&t.k.wt)?, tvec(&t.v.wt)?, tvec(&t.v.b)?);
            let inner = t.inner;
            // diag(w0) M: row c of a (256 x n) matrix times w0[c].
            let scaled = |m: &[f32]| -> Vec<f32> {
                m.chunks_exact(m.len() / w0.len())
                    .zip(w0)
                    .flat_map(|(r, &s)| r.iter().map(move |x| x * s))
                    .collect()
            };
            // Row vector times (256 x 128) matrix in f64 (constants, computed once).
            let vm = |v: &[f32], m: &[f32]| -> Vec<f32> {
                (0..inner)
                    .map(|o| {
                        (0..EMBED)
                            .map(|c| v[c] as f64 * m[c * inner + o] as f64)
                            .sum::<f64>() as f32
                    })
                    .collect()
            };
            let vb = vm(b0, &wv).iter().zip(&bv).map(|(a, b)| a + b).collect();
            let wq = tvec(&layers[1].i2t.q.wt)?;
            let pe_v = tvec(&pe)?;
            crate::cpu::L1Weights {
                kp: tr(&crate::cpu::rows_times(&pe_v, EMBED, &wk, inner), inner),
                qp: tr(
                    &crate::cpu::rows_times(&pe_v, EMBED, &wq, layers[1].i2t.inner),
                    layers[1].i2t.inner,
                ),
                wq: scaled(&wq),
                kw0: vm(w0, &wk),
                vw0: vm(w0, &wv),
                vb,
                wk: scaled(&wk),
                wv: scaled(&wv),
            }
        };
        let w0 = Tensor::from_slice(&norm4[0].w, EMBED, &dev)?;
        let cpu = CpuWeights {
            pe: tvec(&pe)?,
            norm4,
            i2t_bo,
            up: crate::cpu::Upscale {
                b1: tvec(&up1_b)?,
                ln: crate::cpu::Norm {
                    w: up_ln_w,
                    b: up_ln_b,
                    eps: 1e-6,
                },
                w2: tvec(&up2_w)?,
                b2: tvec(&up2_b)?,
            },
            fold,
            l1,
            w0,
        };
        Ok(Self {
            cpu,
            gauss,
            point_pos,
            not_a_point,
            no_mask,
            out_tokens,
            layers,
            final_attn,
            norm_final,
            up1_w,
            up1_b: up1_b.clone(),
            up_ln,
            up2_w,
            up2_b: up2_b.clone(),
            hyper,
            iou_head,
            pe,
            gelu: Gelu::Erf,
        })
    }

    /// The prompt-independent part of the decoder for one image embedding (1, 256, 64, 64).
    pub fn prepare(&self, embedding: &Tensor) -> CResult<ImageCache> {
        let e = embedding.to_dtype(DType::F32)?;
        let src = e
            .reshape((EMBED, TOKENS))?
            .t()?
            .contiguous()?
            .broadcast_add(&self.no_mask)?
            .unsqueeze(0)?;
        let src_pe = (&src + &self.pe)?;
        let l0 = &self.layers[0];
        // (1, 4096, 128) -> (8, 4096, 16): heads as the batch axis.
        let heads0 = |x: Tensor| -> CResult<Tensor> { split_heads(&x)?.squeeze(0) };
        let k0c = l0.t2i.k.fwd(&src_pe)?;
        let v0c = l0.t2i.v.fwd(&src)?;
        let q0c = l0.i2t.q.fwd(&src_pe)?;
        let cpu = if src.device().is_cpu() {
            let s = src.flatten_all()?.to_vec1::<f32>()?;
            let inner = self.layers[1].t2i.inner;
            let s1: Vec<f32> = s
                .chunks_exact(EMBED)
                .flat_map(|r| r.iter().zip(&self.cpu.i2t_bo[0]).map(|(a, b)| a + b))
                .collect();
            let tr = |a: Vec<f32>, c: usize| crate::cpu::transpose(&a, TOKENS, c);
            let i1 = self.layers[1].i2t.inner;
            let l1 = crate::cpu::L1Image {
                ks: tr(
                    crate::cpu::rows_times(&s1, EMBED, &self.cpu.l1.wk, inner),
                    inner,
                ),
                vs: crate::cpu::rows_times(&s1, EMBED, &self.cpu.l1.wv, inner),
                qs: tr(crate::cpu::rows_times(&s1, EMBED, &self.cpu.l1.wq, i1), i1),
            };
            Some(CpuImage {
                l1,
                src_bo: s1,
                s_img: self.cpu.fold.image_part(&s),
                q0: tr(q0c.flatten_all()?.to_vec1::<f32>()?, l0.i2t.inner),
                k0: tr(k0c.flatten_all()?.to_vec1::<f32>()?, l0.t2i.inner),
                v0: v0c.flatten_all()?.to_vec1::<f32>()?,
            })
        } else {
            None
        };
        let (k0, v0, q0) = (heads0(k0c)?, heads0(v0c)?, heads0(q0c)?);
        Ok(ImageCache {
            src,
            k0,
            v0,
            q0,
            cpu,
        })
    }

    /// Layer 0's token-to-image attention against the shared keys and values (prompts
    /// stacked as rows per head), with its residual and `norm2`.
    fn layer0_t2i(&self, img: &ImageCache, q: &Tensor, qpe: &Tensor) -> CResult<Tensor> {
        let l0 = &self.layers[0];
        let b = q.dim(0)?;
        let qq = l0.t2i.q.fwd(&(q + qpe)?)?; // (B, 7, 128)
        let hd = l0.t2i.hd();
        let qq = qq
            .reshape((b, N_TOK, HEADS, hd))?
            .permute((2, 0, 1, 3))?
            .reshape((HEADS, b * N_TOK, hd))?;
        let a = (qq.matmul(&img.k0.t()?)? / l0.t2i.scale())?;
        let a = candle_nn::ops::softmax_last_dim(&a)?.matmul(&img.v0)?; // (8, B*7, 16)
        let a = a
            .reshape((HEADS, b, N_TOK, hd))?
            .permute((1, 2, 0, 3))?
            .reshape((b, N_TOK, HEADS * hd))?;
        l0.norm2.forward(&(q + l0.t2i.o.fwd(&a)?)?)
    }

    /// [`Self::layer0_t2i`] with the 4096-token part per prompt in [`crate::cpu::t2i_shared`].
    fn layer0_t2i_cpu(&self, ci: &CpuImage, q: &Tensor, qpe: &Tensor) -> CResult<Tensor> {
        use rayon::prelude::*;
        let l0 = &self.layers[0];
        let b = q.dim(0)?;
        let qq = tvec(&l0.t2i.q.fwd(&(q + qpe)?)?)?; // (B, 7, 128)
        let n = N_TOK * l0.t2i.inner;
        let scale = l0.t2i.scale() as f32;
        let mut a = vec![0f32; b * n];
        a.par_chunks_mut(n)
            .zip(qq.par_chunks(n))
            .for_each(|(o, qi)| {
                with_scratch(|sc| crate::cpu::t2i_shared(qi, &ci.k0, &ci.v0, scale, o, sc))
            });
        let a = Tensor::from_vec(a, (b, N_TOK, l0.t2i.inner), q.device())?;
        l0.norm2.forward(&(q + l0.t2i.o.fwd(&a)?)?)
    }

    /// Sparse prompt tokens of positive single points given in the 1024 x 1024 input frame:
    /// (B, 7, 256) = [IoU token, 4 mask tokens, point, padding point].
    fn tokens(&self, points: &[[f64; 2]]) -> CResult<Tensor> {
        let b = points.len();
        let dev = self.gauss.device();
        // Reference: coords + 0.5, divided by the input size (1024 for x and y).
        let xy: Vec<f32> = points
            .iter()
            .flat_map(|p| {
                [
                    ((p[0] as f32) + 0.5) / crate::model::IMG as f32,
                    ((p[1] as f32) + 0.5) / crate::model::IMG as f32,
                ]
            })
            .collect();
        let coords = Tensor::from_vec(xy, (b, 2), dev)?;
        let point = pe_encoding(&coords, &self.gauss)?
            .broadcast_add(&self.point_pos)?
            .unsqueeze(1)?;
        let pad = self.not_a_point.unsqueeze(0)?.broadcast_as((b, 1, EMBED))?;
        let out = self
            .out_tokens
            .unsqueeze(0)?
            .broadcast_as((b, 1 + N_MASK_TOKENS, EMBED))?;
        Tensor::cat(&[&out, &point, &pad], 1)?.contiguous()
    }

    /// Low-resolution logits (B, 3, 256, 256) and predicted IoU (B, 3) of the three multimask
    /// outputs for single positive point prompts (x, y) in the 1024 input frame.
    pub fn decode(&self, img: &ImageCache, points: &[[f64; 2]]) -> CResult<(Tensor, Tensor)> {
        self.decode_gelu(img, points, self.gelu)
    }

    /// [`Self::decode`] as plain vectors: masks (B x 3 x 256 x 256, row-major) and IoUs
    /// (B x 3); on the CPU without a tensor round trip.
    pub fn decode_raw(
        &self,
        img: &ImageCache,
        points: &[[f64; 2]],
    ) -> CResult<(Vec<f32>, Vec<f32>)> {
        if points.is_empty() {
            candle_core::bail!("decode: no prompts");
        }
        if img.cpu.is_some() {
            return self.decode_cpu(img, points, self.gelu);
        }
        let (m, iou) = self.decode(img, points)?;
        Ok((tvec(&m)?, tvec(&iou)?))
    }

    /// [`Self::decode`] with an explicit GELU (the tests compare [`Gelu::Tanh`] with candle).
    pub fn decode_gelu(
        &self,
        img: &ImageCache,
        points: &[[f64; 2]],
        gelu_kind: Gelu,
    ) -> CResult<(Tensor, Tensor)> {
        self.decode_with(img, points, gelu_kind, true)
    }

    /// [`Self::decode_gelu`]; `fused_cpu` false runs the upscaling tail with tensor ops on the
    /// CPU too (the path other devices take), for tests.
    pub fn decode_with(
        &self,
        img: &ImageCache,
        points: &[[f64; 2]],
        gelu_kind: Gelu,
        fused_cpu: bool,
    ) -> CResult<(Tensor, Tensor)> {
        let b = points.len();
        if b == 0 {
            candle_core::bail!("decode: no prompts");
        }
        if fused_cpu && img.cpu.is_some() {
            let (m, iou) = self.decode_cpu(img, points, gelu_kind)?;
            let dev = &candle_core::Device::Cpu;
            return Ok((
                Tensor::from_vec(m, (b, 3, 4 * GRID, 4 * GRID), dev)?,
                Tensor::from_vec(iou, (b, 3), dev)?,
            ));
        }
        let mut pf = Prof::new();
        let qpe = self.tokens(points)?;
        let [l0, l1] = &self.layers;

        // ---- layer 0 (skip_first_layer_pe): self attention without residual.
        let q = attention(&l0.self_attn, &qpe, &qpe, &qpe)?;
        let q = l0.norm1.forward(&q)?;
        let q = self.layer0_t2i(img, &q, &qpe)?;
        let q = l0.mlp(&q)?;
        // Image-to-token with the shared queries: the prompts' keys stacked as columns.
        let tq = (&q + &qpe)?;
        let kk = l0.i2t.k.fwd(&tq)?; // (B, 7, 128)
        let hd = l0.i2t.hd();
        let kk = kk
            .reshape((b, N_TOK, HEADS, hd))?
            .permute((2, 3, 0, 1))?
            .reshape((HEADS, hd, b * N_TOK))?;
        let a = (img.q0.matmul(&kk)? / l0.i2t.scale())?; // (8, 4096, B*7)
        let a = candle_nn::ops::softmax_last_dim(&a.reshape((HEADS, TOKENS, b, N_TOK))?)?;
        // (8, 4096, B, 7) -> (B, 4096, 8 x 7), then the output projection folded into the
        // tokens' values (see i2t_output).
        let a = a
            .permute((2, 1, 0, 3))?
            .reshape((b, TOKENS, HEADS * N_TOK))?;
        let a = i2t_output(&l0.i2t, &a, &q)?;
        let keys = l0.norm4.forward(&img.src.broadcast_add(&a)?)?; // (B, 4096, 256)

        pf.mark("layer 0");
        // ---- layer 1: per-prompt image tokens from here on.
        let qp = (&q + &qpe)?;
        let q = l1
            .norm1
            .forward(&(&q + attention(&l1.self_attn, &qp, &qp, &q)?)?)?;
        let kpe = keys.broadcast_add(&self.pe)?;
        let a = t2i_reassoc(&l1.t2i, &(&q + &qpe)?, &kpe, &keys)?;
        let q = l1.norm2.forward(&(q + a)?)?;
        let q = l1.mlp(&q)?;
        let tq = (&q + &qpe)?;
        let a = i2t_reassoc(&l1.i2t, &kpe, &tq, &q)?;
        drop(kpe);
        let keys = l1.norm4.forward(&(keys + a)?)?;

        pf.mark("layer 1");
        // ---- final token-to-image attention.
        let kpe = keys.broadcast_add(&self.pe)?;
        let a = t2i_reassoc(&self.final_attn, &(&q + &qpe)?, &kpe, &keys)?;
        drop(kpe);
        let q = self.norm_final.forward(&(q + a)?)?;

        pf.mark("final attention");
        // ---- heads: IoU of masks 1..3 and their hypernetwork weights (B, 3, 32).
        let iou = self
            .iou_head
            .fwd(&q.narrow(1, 0, 1)?.squeeze(1)?)?
            .narrow(1, 1, 3)?;
        let mut hyper = Vec::with_capacity(3);
        for k in 1..N_MASK_TOKENS {
            hyper.push(self.hyper[k].fwd(&q.narrow(1, 1 + k, 1)?.squeeze(1)?)?);
        }
        let hyper = Tensor::stack(&hyper, 1)?; // (B, 3, 32)

        // ---- upscaling: two kernel-2 stride-2 transposed convolutions as GEMMs on
        // channel-last rows (b, y, x) -> (b, y, x, i1, j1) -> (b, y, x, i1, j1, i2, j2).
        let u = keys.reshape((b * TOKENS, EMBED))?.matmul(&self.up1_w)?;
        drop(keys);
        pf.mark("heads + first upscaling GEMM");
        let m = self.upscale_tensor(u, &hyper, b, gelu_kind)?;
        pf.mark("upscaling tail");
        Ok((m, iou))
    }

    /// Rest of the upscaling with tensor ops (any device): `u` = first GEMM without its bias
    /// (B 4096, 4 x 64).
    fn upscale_tensor(&self, u: Tensor, hyper: &Tensor, b: usize, g: Gelu) -> CResult<Tensor> {
        let (c1, c2) = (EMBED / 4, EMBED / 8);
        let u = u
            .broadcast_add(&self.up1_b)?
            .reshape((b * TOKENS * 4, c1))?;
        let u = gelu(&self.up_ln.forward(&u)?, g)?;
        let u = u.matmul(&self.up2_w)?.broadcast_add(&self.up2_b)?;
        let u = gelu(&u, g)?.reshape((b, TOKENS * 16, c2))?;
        // masks (B, 3, pixels) in the shuffled pixel order, then the single permutation
        // (b, k, y, x, i1, j1, i2, j2) -> (b, k, y, i1, i2, x, j1, j2) = (b, k, Y, X).
        let m = hyper.matmul(&u.t()?)?;
        m.reshape(vec![b, 3, GRID, GRID, 2, 2, 2, 2])?
            .permute(vec![0, 1, 2, 4, 6, 3, 5, 7])?
            .contiguous()?
            .reshape((b, 3, 4 * GRID, 4 * GRID))
    }

    /// The decoder on the CPU with the image-side work in [`crate::cpu`] (one prompt per
    /// rayon task, buffers updated in place) and the token-side work batched in candle.
    /// Returns the masks (B x 3 x 256 x 256, row-major) and IoUs (B x 3).
    fn decode_cpu(
        &self,
        img: &ImageCache,
        points: &[[f64; 2]],
        g: Gelu,
    ) -> CResult<(Vec<f32>, Vec<f32>)> {
        use crate::cpu::{self, HT, TOKENS as NTOK};
        use rayon::prelude::*;
        let b = points.len();
        let ci = img
            .cpu
            .as_ref()
            .ok_or_else(|| candle_core::Error::Msg("decode_cpu: image not on the CPU".into()))?;
        let q0 = &ci.q0;
        let cw = &self.cpu;
        let n_img = NTOK * EMBED;
        let n_tok = HT * EMBED;
        let mut pf = Prof::new();
        let qpe = self.tokens(points)?;
        let [l0, l1] = &self.layers;

        // ---- layer 0, token side (as `decode_with`).
        let q = attention(&l0.self_attn, &qpe, &qpe, &qpe)?;
        let q = l0.norm1.forward(&q)?;
        pf.mark("layer 0 self attention");
        let q = self.layer0_t2i_cpu(ci, &q, &qpe)?;
        pf.mark("layer 0 token-to-image (shared keys)");
        let q = l0.mlp(&q)?;
        let tq = (&q + &qpe)?;
        let kk = tvec(&l0.i2t.k.fwd(&tq)?)?; // (B, 7, 128)
        let vt = tvec(&i2t_values(&l0.i2t, &q)?)?; // (B, 56, 256)
        let kb0 = [0f32; HT];
        let n_kk = N_TOK * l0.i2t.inner;
        // Per prompt: image tokens, the folded first upscaling GEMM (cpu::Fold) and layer 1's
        // norm statistics. Reused across calls of this thread (every element is written before
        // it is read: keys and ys by layer 0's first products, the statistics by the norm passes), which
        // spares the page faults of fresh 4 MB-per-prompt allocations.
        let (mut keys, mut ys, mut stats, mut a0, mut st0) =
            WORK.with(|w| std::mem::take(&mut *w.borrow_mut()));
        keys.resize(b * n_img, 0.0);
        ys.resize(b * n_img, 0.0);
        stats.resize(b * 2 * NTOK, 0.0);
        a0.resize(b * NTOK * HT, 0.0);
        st0.resize(b * 2 * NTOK, 0.0);
        let sc0 = l0.i2t.scale() as f32;
        pf.mark("layer 0 token side");
        keys.par_chunks_mut(n_img)
            .zip(ys.par_chunks_mut(n_img))
            .zip(a0.par_chunks_mut(NTOK * HT))
            .zip(st0.par_chunks_mut(2 * NTOK))
            .enumerate()
            .for_each(|(i, (((k, y), a0), st0))| {
                with_scratch(|sc| {
                    cpu::i2t_update(
                        k,
                        cpu::Scores::Shared(q0),
                        &kk[i * n_kk..(i + 1) * n_kk],
                        &kb0,
                        &vt[i * n_tok..(i + 1) * n_tok],
                        &cw.i2t_bo[0],
                        sc0,
                        &cw.norm4[0],
                        &cw.fold,
                        y,
                        cpu::Side::Layer0 {
                            s_img: &ci.s_img,
                            src_bo: &ci.src_bo,
                            a0,
                            stats: st0,
                        },
                        sc,
                    )
                })
            });
        pf.mark("layer 0");

        // ---- layer 1.
        let qp = (&q + &qpe)?;
        let q = l1
            .norm1
            .forward(&(&q + attention(&l1.self_attn, &qp, &qp, &q)?)?)?;
        pf.mark("layer 1 self attention");
        let a = self.t2i_layer1_cpu(ci, &(&q + &qpe)?, &vt, &a0, &st0)?;
        pf.mark("layer 1 token-to-image");
        let q = l1.norm2.forward(&(q + a)?)?;
        let q = l1.mlp(&q)?;
        let tq = (&q + &qpe)?;
        let kk1 = l1.i2t.k.fwd(&tq)?; // (B, 7, 128)
        let (kt, kb) = i2t_keys(&l1.i2t, &kk1)?;
        let (kt, kb, kk1) = (tvec(&kt)?, tvec(&kb)?, tvec(&kk1)?);
        let vt0 = vt;
        let vt = tvec(&i2t_values(&l1.i2t, &q)?)?;
        let sc1 = l1.i2t.scale() as f32;
        pf.mark("layer 1 token side");
        keys.par_chunks_mut(n_img)
            .zip(ys.par_chunks_mut(n_img))
            .zip(stats.par_chunks_mut(2 * NTOK))
            .enumerate()
            .for_each(|(i, ((k, y), st))| {
                with_scratch(|sc| {
                    cpu::i2t_update(
                        k,
                        cpu::Scores::LowRank(cpu::LowRank {
                            k: &kk1[i * n_kk..(i + 1) * n_kk],
                            a0: &a0[i * NTOK * HT..(i + 1) * NTOK * HT],
                            stats0: &st0[i * 2 * NTOK..(i + 1) * 2 * NTOK],
                            vt0: &vt0[i * n_tok..(i + 1) * n_tok],
                            qs: &ci.l1.qs,
                            qp: &cw.l1.qp,
                            w0: &cw.norm4[0].w,
                            b0: &cw.norm4[0].b,
                        }),
                        &kt[i * n_tok..(i + 1) * n_tok],
                        &kb[i * HT..(i + 1) * HT],
                        &vt[i * n_tok..(i + 1) * n_tok],
                        &cw.i2t_bo[1],
                        sc1,
                        &cw.norm4[1],
                        &cw.fold,
                        y,
                        cpu::Side::Layer1 { stats: st },
                        sc,
                    )
                })
            });
        pf.mark("layer 1");

        // ---- final token-to-image attention, for the 4 tokens read after it: the IoU token
        // and mask tokens 1..3 (mask token 0 belongs to the single-mask output, the point
        // tokens are dropped). Each query's attention is independent of the others'.
        let keep = Tensor::new(&[0u32, 2, 3, 4], q.device())?;
        let q = q.index_select(&keep, 1)?;
        let qpe = qpe.index_select(&keep, 1)?;
        let a = self.t2i_cpu(&self.final_attn, &(&q + &qpe)?, &keys)?;
        let q = self.norm_final.forward(&(q + a)?)?;
        pf.mark("final attention");

        // ---- heads (token k of `q` is the reference's token 0, 2, 3, 4).
        let iou = self
            .iou_head
            .fwd(&q.narrow(1, 0, 1)?.squeeze(1)?)?
            .narrow(1, 1, 3)?;
        let mut hyper = Vec::with_capacity(3);
        for k in 1..N_MASK_TOKENS {
            hyper.push(self.hyper[k].fwd(&q.narrow(1, k, 1)?.squeeze(1)?)?);
        }
        let hyper = tvec(&Tensor::stack(&hyper, 1)?)?; // (B, 3, 32)
        const P: usize = 256 * 256;
        let mut out = vec![0f32; b * 3 * P];
        let c2 = EMBED / 8;
        out.par_chunks_mut(3 * P).enumerate().for_each(|(i, o)| {
            with_scratch(|sc| {
                cpu::upscale(
                    &ys[i * n_img..(i + 1) * n_img],
                    &stats[i * 2 * NTOK..(i + 1) * 2 * NTOK],
                    &cw.fold,
                    &cw.up,
                    &hyper[i * 3 * c2..(i + 1) * 3 * c2],
                    g,
                    o,
                    sc,
                )
            })
        });
        pf.mark("upscaling");
        WORK.with(|w| *w.borrow_mut() = (keys, ys, stats, a0, st0));
        Ok((out, tvec(&iou)?))
    }

    /// Layer 1's token-to-image attention of all prompts from layer 0's attention weights
    /// `a0` (B x 4096 x 56), norm statistics `st0` (B x 4096 x 2) and token values `vt0`
    /// (B x 56 x 256), without the prompts' image tokens ([`crate::cpu::t2i_layer1`]).
    fn t2i_layer1_cpu(
        &self,
        ci: &CpuImage,
        q_tok: &Tensor,
        vt0: &[f32],
        a0: &[f32],
        st0: &[f32],
    ) -> CResult<Tensor> {
        use crate::cpu::{self, HT, TOKENS as NTOK};
        use rayon::prelude::*;
        let at = &self.layers[1].t2i;
        let b = q_tok.dim(0)?;
        let qc = at.q.fwd(q_tok)?; // (B, 7, 128)
        let z = per_head(&split_heads(&qc)?, &at.wk_h)?
            .reshape((b, HT, EMBED))?
            .broadcast_mul(&self.cpu.w0)?;
        let (qc, z) = (tvec(&qc)?, tvec(&z)?);
        let n_q = N_TOK * at.inner;
        let n_tok = HT * EMBED;
        let scale = at.scale() as f32;
        let mut out = vec![0f32; b * n_q];
        out.par_chunks_mut(n_q).enumerate().for_each(|(i, o)| {
            with_scratch(|sc| {
                cpu::t2i_layer1(
                    &qc[i * n_q..(i + 1) * n_q],
                    &z[i * n_tok..(i + 1) * n_tok],
                    &vt0[i * n_tok..(i + 1) * n_tok],
                    &a0[i * NTOK * HT..(i + 1) * NTOK * HT],
                    &st0[i * 2 * NTOK..(i + 1) * 2 * NTOK],
                    &ci.l1,
                    &self.cpu.l1,
                    scale,
                    o,
                    sc,
                )
            })
        });
        let out = Tensor::from_vec(out, (b, N_TOK, at.inner), q_tok.device())?;
        at.o.fwd(&out)
    }

    /// Token-to-image attention of all prompts against their own image tokens `keys`
    /// (B x 4096 x 256, plain buffer): keys folded to the token side (`t2i_tokens`), the
    /// 4096-token part per prompt in [`crate::cpu::t2i_aggregate`], the rest batched.
    fn t2i_cpu(&self, at: &Attn, q_tok: &Tensor, keys: &[f32]) -> CResult<Tensor> {
        use crate::cpu::{self, TOKENS as NTOK};
        use rayon::prelude::*;
        let b = q_tok.dim(0)?;
        let (qt, qb) = t2i_tokens(at, q_tok)?;
        let (qt, qb) = (tvec(&qt)?, tvec(&qb)?);
        let rows = HEADS * q_tok.dim(1)?;
        let (n_img, n_tok) = (NTOK * EMBED, rows * EMBED);
        let scale = at.scale() as f32;
        let pe = &self.cpu.pe;
        let mut agg = vec![0f32; b * n_tok];
        agg.par_chunks_mut(n_tok).enumerate().for_each(|(i, a)| {
            with_scratch(|sc| {
                cpu::t2i_aggregate(
                    &keys[i * n_img..(i + 1) * n_img],
                    pe,
                    &qt[i * n_tok..(i + 1) * n_tok],
                    &qb[i * rows..(i + 1) * rows],
                    scale,
                    a,
                    sc,
                )
            })
        });
        let agg = Tensor::from_vec(agg, (b, rows, EMBED), q_tok.device())?;
        t2i_finish(at, &agg)
    }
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
fn erf(x: f32) -> f32 {
    let xa = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * xa);
    let p = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152 + t * 1.061_405_4))));
    let y = 1.0 - p * exp_f32(-xa * xa);
    y.copysign(x)
}

thread_local! {
    /// Per-thread scratch of the CPU image-side stages, reused across calls (every stage
    /// overwrites what it reads, so reuse does not change results).
    static SCRATCH: std::cell::RefCell<Option<crate::cpu::Scratch>> =
        const { std::cell::RefCell::new(None) };
}

/// Image tokens, folded upscaling rows, layer 1's norm statistics, layer 0's attention
/// weights and norm statistics, per prompt.
type Work = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

thread_local! {
    /// The per-prompt image-side buffers of [`FastDecoder::decode_cpu`], kept per calling
    /// thread between calls.
    #[allow(clippy::type_complexity)]
    static WORK: std::cell::RefCell<Work> = const {
        std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()))
    };
}

fn with_scratch<R>(f: impl FnOnce(&mut crate::cpu::Scratch) -> R) -> R {
    SCRATCH.with(|c| {
        let mut c = c.borrow_mut();
        f(c.get_or_insert_with(crate::cpu::Scratch::new))
    })
}

/// Stage timer of the decoder, printed to stderr when `GRAINBREAK_SAM_PROFILE` is set (used to
/// find where the decoder's time goes; silent otherwise).
struct Prof {
    on: bool,
    t: std::time::Instant,
}

impl Prof {
    fn new() -> Self {
        Self {
            on: std::env::var_os("GRAINBREAK_SAM_PROFILE").is_some(),
            t: std::time::Instant::now(),
        }
    }
    fn mark(&mut self, what: &str) {
        if self.on {
            eprintln!(
                "sam decoder: {what:<40} {:8.1} ms",
                self.t.elapsed().as_secs_f64() * 1e3
            );
            self.t = std::time::Instant::now();
        }
    }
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
