//! The decoder's layers as loaded from the checkpoint (same tensor names as the reference),
//! and [`FastDecoder::new`], which also derives the plain-buffer weights of the CPU path.

use super::{CResult, CpuWeights, FastDecoder, Gelu};
use crate::consts::{EMBED, GRID, HEADS, N_MASK_TOKENS, TOKENS};
use candle_core::{DType, Module, Tensor, D};
use candle_nn::{LayerNorm, VarBuilder};

/// A linear layer applied to the last axis of any-rank input.
pub(super) struct Lin {
    pub(super) wt: Tensor,
    pub(super) b: Tensor,
}

impl Lin {
    pub(super) fn new(vb: VarBuilder, inp: usize, out: usize) -> CResult<Self> {
        let w = vb.get((out, inp), "weight")?;
        let b = vb.get(out, "bias")?;
        Ok(Self {
            wt: w.t()?.contiguous()?,
            b,
        })
    }
    pub(super) fn fwd(&self, x: &Tensor) -> CResult<Tensor> {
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
pub(super) struct Mlp(Vec<Lin>);

impl Mlp {
    pub(super) fn new(
        vb: VarBuilder,
        inp: usize,
        hidden: usize,
        out: usize,
        n: usize,
    ) -> CResult<Self> {
        let vb = vb.pp("layers");
        let mut v = Vec::with_capacity(n);
        for i in 0..n {
            let a = if i == 0 { inp } else { hidden };
            let b = if i + 1 == n { out } else { hidden };
            v.push(Lin::new(vb.pp(i), a, b)?);
        }
        Ok(Self(v))
    }
    pub(super) fn fwd(&self, x: &Tensor) -> CResult<Tensor> {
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
pub(super) struct Attn {
    pub(super) q: Lin,
    pub(super) k: Lin,
    pub(super) v: Lin,
    pub(super) o: Lin,
    pub(super) inner: usize,
    /// Per-head views of the projections for the reassociated cross attentions:
    /// `wq_h`, `wk_h` (H, d, 256) = W reshaped; `bq_h`, `bk_h` (H, d, 1);
    /// `wv_ht` (H, 256, d) = per-head W_v transposed, `bv_h` (H, 1, d);
    /// `wo_ht` (H, d, 256) = per-head columns of W_out, transposed.
    pub(super) wq_h: Tensor,
    pub(super) bq_h: Tensor,
    pub(super) wk_h: Tensor,
    pub(super) bk_h: Tensor,
    pub(super) wv_ht: Tensor,
    pub(super) bv_h: Tensor,
    pub(super) wo_ht: Tensor,
}

impl Attn {
    pub(super) fn new(vb: VarBuilder, downsample: usize) -> CResult<Self> {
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
    pub(super) fn hd(&self) -> usize {
        self.inner / HEADS
    }
    pub(super) fn scale(&self) -> f64 {
        (self.hd() as f64).sqrt()
    }
}

pub(super) struct Block {
    pub(super) self_attn: Attn,
    pub(super) norm1: LayerNorm,
    pub(super) t2i: Attn,
    pub(super) norm2: LayerNorm,
    pub(super) lin1: Lin,
    pub(super) lin2: Lin,
    pub(super) norm3: LayerNorm,
    pub(super) i2t: Attn,
    pub(super) norm4: LayerNorm,
}

impl Block {
    pub(super) fn new(vb: VarBuilder) -> CResult<Self> {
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
    pub(super) fn mlp(&self, q: &Tensor) -> CResult<Tensor> {
        let m = self.lin2.fwd(&self.lin1.fwd(q)?.relu()?)?;
        self.norm3.forward(&(q + m)?)
    }
}

pub(super) fn tvec(t: &Tensor) -> CResult<Vec<f32>> {
    t.to_dtype(DType::F32)?
        .to_device(&candle_core::Device::Cpu)?
        .flatten_all()?
        .to_vec1::<f32>()
}

/// Transposed-convolution weight (C, O, 2, 2) -> GEMM matrix (C, 4 O) with columns (i, j, o),
/// and the bias repeated for the 4 positions.
pub(super) fn convt_as_gemm(vb: VarBuilder, c: usize, o: usize) -> CResult<(Tensor, Tensor)> {
    let w = vb.get((c, o, 2, 2), "weight")?;
    let b = vb.get(o, "bias")?;
    let wm = w.permute((0, 2, 3, 1))?.reshape((c, 4 * o))?.contiguous()?;
    let bt = Tensor::cat(&[&b, &b, &b, &b], 0)?;
    Ok((wm, bt))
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
        let tr = |a: &[f32], c: usize| crate::kernels::transpose(a, TOKENS, c);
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
            portable_kernels: false,
            profile: false,
        })
    }
}

/// The reference `PositionEmbeddingRandom._pe_encoding` of points already normalised to
/// [0, 1]: `[sin(2 pi (2c - 1) G), cos(...)]`, (N, 2) -> (N, 256).
pub(super) fn pe_encoding(coords: &Tensor, gauss: &Tensor) -> CResult<Tensor> {
    let c = coords.affine(2., -1.)?.matmul(gauss)?;
    let c = (c * (2. * std::f64::consts::PI))?;
    Tensor::cat(&[c.sin()?, c.cos()?], D::Minus1)
}
