//! The decoder on the CPU: image-side work per prompt in [`crate::cpu`] (one prompt per
//! rayon task, buffers updated in place), token-side work batched in candle.

use super::layers::{
    attention, i2t_keys, i2t_values, per_head, split_heads, t2i_finish, t2i_tokens,
};
use super::weights::{tvec, Attn};
use super::{CResult, CpuImage, FastDecoder, Gelu, ImageCache, Prof};
use crate::consts::{EMBED, HEADS, N_MASK_TOKENS, N_TOK};
use candle_core::{Module, Tensor};

impl FastDecoder {
    /// [`Self::layer0_t2i`] with the 4096-token part per prompt in [`crate::cpu::t2i_shared`].
    pub(super) fn layer0_t2i_cpu(
        &self,
        ci: &CpuImage,
        q: &Tensor,
        qpe: &Tensor,
    ) -> CResult<Tensor> {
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

    /// The decoder on the CPU with the image-side work in [`crate::cpu`] (one prompt per
    /// rayon task, buffers updated in place) and the token-side work batched in candle.
    /// Returns the masks (B x 3 x 256 x 256, row-major) and IoUs (B x 3).
    pub(super) fn decode_cpu(
        &self,
        img: &ImageCache,
        points: &[[f64; 2]],
        g: Gelu,
    ) -> CResult<(Vec<f32>, Vec<f32>)> {
        use crate::consts::{HT, TOKENS as NTOK};
        use crate::cpu;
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
        let mut pf = Prof::new(self.profile);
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
                    self.portable_kernels,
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
    pub(super) fn t2i_layer1_cpu(
        &self,
        ci: &CpuImage,
        q_tok: &Tensor,
        vt0: &[f32],
        a0: &[f32],
        st0: &[f32],
    ) -> CResult<Tensor> {
        use crate::consts::{HT, TOKENS as NTOK};
        use crate::cpu;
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
    pub(super) fn t2i_cpu(&self, at: &Attn, q_tok: &Tensor, keys: &[f32]) -> CResult<Tensor> {
        use crate::consts::TOKENS as NTOK;
        use crate::cpu;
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

thread_local! {
    /// Per-thread scratch of the CPU image-side stages, reused across calls (every stage
    /// overwrites what it reads, so reuse does not change results).
    static SCRATCH: std::cell::RefCell<Option<crate::cpu::Scratch>> =
        const { std::cell::RefCell::new(None) };
}

/// Image tokens, folded upscaling rows, layer 1's norm statistics, layer 0's attention
/// weights and norm statistics, per prompt.
pub(super) type Work = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

thread_local! {
    /// The per-prompt image-side buffers of [`FastDecoder::decode_cpu`], kept per calling
    /// thread between calls.
    #[allow(clippy::type_complexity)]
    static WORK: std::cell::RefCell<Work> = const {
        std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()))
    };
}

pub(super) fn with_scratch<R>(f: impl FnOnce(&mut crate::cpu::Scratch) -> R) -> R {
    SCRATCH.with(|c| {
        let mut c = c.borrow_mut();
        f(c.get_or_insert_with(crate::cpu::Scratch::new))
    })
}
