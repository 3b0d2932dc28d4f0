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

use candle_core::{DType, Tensor};
use candle_nn::LayerNorm;

mod cpu_path;
mod layers;
mod tensor_path;
mod weights;

pub use crate::consts::{EMBED, GRID};
use crate::consts::{N_MASK_TOKENS, TOKENS};
use layers::split_heads;
use weights::pe_encoding;
use weights::{tvec, Attn, Block, Mlp};

type CResult<T> = candle_core::Result<T>;

pub use crate::kernels::Gelu;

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
    /// GELU of the upscaling ([`Gelu::Erf`], the reference's, by default).
    pub gelu: Gelu,
    /// The portable loops of the CPU upscaling tail even where AVX2 + FMA exist
    /// ([`crate::SamOptions::portable_kernels`]).
    pub portable_kernels: bool,
    /// Stage times printed to stderr ([`crate::SamOptions::profile`]).
    pub profile: bool,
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

impl FastDecoder {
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
            let tr = |a: Vec<f32>, c: usize| crate::kernels::transpose(&a, TOKENS, c);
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
                    ((p[0] as f32) + 0.5) / crate::consts::IMG as f32,
                    ((p[1] as f32) + 0.5) / crate::consts::IMG as f32,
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
}

/// Stage timer of the decoder, printed to stderr when [`FastDecoder::profile`] is set (used
/// to find where the decoder's time goes; silent otherwise).
struct Prof {
    on: bool,
    t: std::time::Instant,
}

impl Prof {
    fn new(on: bool) -> Self {
        Self {
            on,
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
