//! The decoder with tensor operations only (any candle device; on the CPU for tests).

use super::layers::{attention, gelu, i2t_output, i2t_reassoc, t2i_reassoc};
use super::{CResult, FastDecoder, Gelu, ImageCache, Prof};
use crate::consts::{EMBED, GRID, HEADS, N_MASK_TOKENS, N_TOK, TOKENS};
use candle_core::{Module, Tensor};

impl FastDecoder {
    /// Layer 0's token-to-image attention against the shared keys and values (prompts
    /// stacked as rows per head), with its residual and `norm2`.
    pub(super) fn layer0_t2i(&self, img: &ImageCache, q: &Tensor, qpe: &Tensor) -> CResult<Tensor> {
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
        let mut pf = Prof::new(self.profile);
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
    pub(super) fn upscale_tensor(
        &self,
        u: Tensor,
        hyper: &Tensor,
        b: usize,
        g: Gelu,
    ) -> CResult<Tensor> {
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
}
