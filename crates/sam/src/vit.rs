//! SAM's ViT image encoder (ViT-B / ViT-L / ViT-H) on the CPU with a fused attention core.
//!
//! The network is the reference's `ImageEncoderViT` (and candle-transformers' port of it,
//! the same tensor names and weights): patch embedding, absolute positions, blocks of
//! windowed (14 x 14) or global multi-head attention with decomposed relative positions and
//! an MLP, and the convolutional neck. Everything but the attention core runs with the same
//! candle layers as candle-transformers. The core `softmax(q k^T / sqrt(d) + rel) v` is done
//! here, per (window, head, block of 64 queries), with the scores of a block kept in one
//! buffer from the product to the weighted sum.
//!
//! Why: candle materialises the scores of a global-attention block as a 12 x 4096 x 4096
//! tensor (805 MB for ViT-B), then a second one with the relative positions added and a
//! third after the softmax, and its softmax calls the library `exp` per element. Measured on
//! the project's 2-core machine (random ViT-B weights, one 1024 x 1024 image): candle's
//! encoder 20.5 s, this one 15.4 s, 13.4 s with the rows compiled for AVX2 (candle 24.5 s in
//! that run).
//!
//! Determinism: each output row is computed by one task with single-threaded matrix
//! products, so the result does not depend on the thread count.

use crate::kernels::mm;
use candle_core::{Module, Tensor};
use candle_nn::{LayerNorm, VarBuilder};
use candle_transformers::models::segment_anything::{linear, LayerNorm2d, Linear, MlpBlock};

type CResult<T> = candle_core::Result<T>;

/// Queries per attention task.
const QB: usize = 64;

struct Attn {
    qkv: Linear,
    proj: Linear,
    heads: usize,
    /// Relative position tables `rel_pos_h`, `rel_pos_w` ((2 s - 1) x d each).
    rel_h: Vec<f32>,
    rel_w: Vec<f32>,
}

struct Block {
    norm1: LayerNorm,
    attn: Attn,
    norm2: LayerNorm,
    mlp: MlpBlock,
    /// 0 for global attention.
    window: usize,
}

/// The encoder of a ViT-B/L/H SAM checkpoint (`vb` at `image_encoder`).
pub struct VitCpu {
    patch: candle_nn::Conv2d,
    pos: Tensor,
    blocks: Vec<Block>,
    neck_conv1: candle_nn::Conv2d,
    neck_ln1: LayerNorm2d,
    neck_conv2: candle_nn::Conv2d,
    neck_ln2: LayerNorm2d,
}

/// Image size, patch size, window size and neck width of every SAM ViT.
const IMG: usize = 1024;
const PATCH: usize = 16;
const WINDOW: usize = 14;
const OUT: usize = 256;

impl VitCpu {
    /// Loads the encoder: width `dim`, `depth` blocks, `heads`, global attention at
    /// `global` (the block indices), as candle-transformers' `Sam::new`.
    pub fn new(
        dim: usize,
        depth: usize,
        heads: usize,
        global: &[usize],
        vb: VarBuilder,
    ) -> CResult<Self> {
        let grid = IMG / PATCH;
        let patch = candle_nn::conv2d(
            3,
            dim,
            PATCH,
            candle_nn::Conv2dConfig {
                stride: PATCH,
                ..Default::default()
            },
            vb.pp("patch_embed.proj"),
        )?;
        let pos = vb.get((1, grid, grid, dim), "pos_embed")?;
        let d = dim / heads;
        let mut blocks = Vec::with_capacity(depth);
        for i in 0..depth {
            let bv = vb.pp(format!("blocks.{i}"));
            let window = if global.contains(&i) { 0 } else { WINDOW };
            let s = if window == 0 { grid } else { window };
            let av = bv.pp("attn");
            let table = |n: &str| -> CResult<Vec<f32>> {
                av.get((2 * s - 1, d), n)?.flatten_all()?.to_vec1::<f32>()
            };
            blocks.push(Block {
                norm1: candle_nn::layer_norm(dim, 1e-6, bv.pp("norm1"))?,
                attn: Attn {
                    qkv: linear(av.pp("qkv"), dim, 3 * dim, true)?,
                    proj: linear(av.pp("proj"), dim, dim, true)?,
                    heads,
                    rel_h: table("rel_pos_h")?,
                    rel_w: table("rel_pos_w")?,
                },
                norm2: candle_nn::layer_norm(dim, 1e-6, bv.pp("norm2"))?,
                mlp: MlpBlock::new(dim, 4 * dim, candle_nn::Activation::Gelu, bv.pp("mlp"))?,
                window,
            });
        }
        let neck_conv1 =
            candle_nn::conv2d_no_bias(dim, OUT, 1, Default::default(), vb.pp("neck.0"))?;
        let neck_conv2 = candle_nn::conv2d_no_bias(
            OUT,
            OUT,
            3,
            candle_nn::Conv2dConfig {
                padding: 1,
                ..Default::default()
            },
            vb.pp("neck.2"),
        )?;
        Ok(Self {
            patch,
            pos,
            blocks,
            neck_conv1,
            neck_ln1: LayerNorm2d::new(OUT, 1e-6, vb.pp("neck.1"))?,
            neck_conv2,
            neck_ln2: LayerNorm2d::new(OUT, 1e-6, vb.pp("neck.3"))?,
        })
    }

    /// Image embedding (1, 256, 64, 64) of a preprocessed image (1, 3, 1024, 1024).
    pub fn forward(&self, img: &Tensor) -> CResult<Tensor> {
        let mut xs = img
            .apply(&self.patch)?
            .permute((0, 2, 3, 1))?
            .broadcast_add(&self.pos)?;
        for b in &self.blocks {
            xs = b.forward(&xs)?;
        }
        xs.permute((0, 3, 1, 2))?
            .apply(&self.neck_conv1)?
            .apply(&self.neck_ln1)?
            .apply(&self.neck_conv2)?
            .apply(&self.neck_ln2)
    }
}

impl Block {
    fn forward(&self, xs: &Tensor) -> CResult<Tensor> {
        let x = self.norm1.forward(xs)?;
        let (_, h, w, _) = x.dims4()?;
        let x = if self.window > 0 {
            let (win, pad) = window_partition(x, self.window)?;
            window_unpartition(self.attn.forward(&win)?, self.window, pad, (h, w))?
        } else {
            self.attn.forward(&x)?
        };
        let x = (x + xs)?;
        &x + x.apply(&self.norm2)?.apply(&self.mlp)?
    }
}

impl Attn {
    /// `xs` (B, h, w, c) -> (B, h, w, c).
    fn forward(&self, xs: &Tensor) -> CResult<Tensor> {
        let (b, h, w, c) = xs.dims4()?;
        let qkv = self
            .qkv
            .forward(&xs.flatten_to(1)?)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let out = attention_core(&qkv, (b, h, w, c), self.heads, &self.rel_h, &self.rel_w);
        let out = Tensor::from_vec(out, (b, h * w, c), xs.device())?;
        self.proj.forward(&out)?.reshape((b, h, w, c))
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `softmax(q k^T / sqrt(d) + rel_h + rel_w) v` of every (batch item, head) of `qkv`
/// ((B, h w, 3, heads, d) row-major, the output of the `qkv` projection), with the
/// reference's decomposed relative positions: for query (qy, qx) and key (ky, kx),
/// `rel_h = q . rel_pos_h[qy - ky + h - 1]` and `rel_w = q . rel_pos_w[qx - kx + w - 1]`
/// with the unscaled query. Returns (B, h w, heads d) with columns (head, j).
fn attention_core(
    qkv: &[f32],
    (b, h, w, c): (usize, usize, usize, usize),
    heads: usize,
    rel_h: &[f32],
    rel_w: &[f32],
) -> Vec<f32> {
    use rayon::prelude::*;
    let n = h * w;
    let d = c / heads;
    let scale = 1.0 / (d as f32).sqrt();
    let (nrh, nrw) = (2 * h - 1, 2 * w - 1);
    assert!(qkv.len() == b * n * 3 * c && rel_h.len() == nrh * d && rel_w.len() == nrw * d);
    assert!(w <= 128, "window width {w} above 128");
    let nqb = n.div_ceil(QB);
    let tasks: Vec<(usize, usize, usize)> = (0..b)
        .flat_map(|bi| (0..heads).flat_map(move |hh| (0..nqb).map(move |qb| (bi, hh, qb))))
        .collect();
    let parts: Vec<Vec<f32>> = tasks
        .par_iter()
        .map(|&(bi, hh, qb)| {
            let i0 = qb * QB;
            let m = QB.min(n - i0);
            let base = bi * n * 3 * c + hh * d;
            let mut o = vec![0f32; m * d];
            SCRATCH.with(|sc| {
                let mut sc = sc.borrow_mut();
                let need = m * d + m * n + m * (nrh + nrw);
                if sc.len() < need {
                    sc.resize(need, 0.0);
                }
                let (qs, rest) = sc.split_at_mut(m * d);
                let (s, t) = rest.split_at_mut(m * n);
                let (th, tw) = t[..m * (nrh + nrw)].split_at_mut(m * nrh);
                let q = &qkv[base + i0 * 3 * c..];
                for (r, row) in qs.chunks_exact_mut(d).enumerate() {
                    for (x, &v) in row.iter_mut().zip(&q[r * 3 * c..r * 3 * c + d]) {
                        *x = v * scale;
                    }
                }
                // Scores (q scale) k^T, then the relative-position tables against the query.
                mm(
                    (m, n, d),
                    s,
                    (n, false),
                    qs,
                    (d, 1),
                    &qkv[base + c..],
                    (1, 3 * c),
                );
                mm((m, nrh, d), th, (nrh, false), q, (3 * c, 1), rel_h, (1, d));
                mm((m, nrw, d), tw, (nrw, false), q, (3 * c, 1), rel_w, (1, d));
                rel_softmax(&mut s[..m * n], th, tw, i0, h, w);
                mm(
                    (m, d, n),
                    &mut o,
                    (d, false),
                    s,
                    (n, 1),
                    &qkv[base + 2 * c..],
                    (3 * c, 1),
                );
            });
            o
        })
        .collect();
    let mut out = vec![0f32; b * n * c];
    for (&(bi, hh, qb), o) in tasks.iter().zip(&parts) {
        let i0 = qb * QB;
        for (r, row) in o.chunks_exact(d).enumerate() {
            let at = (bi * n + i0 + r) * c + hh * d;
            out[at..at + d].copy_from_slice(row);
        }
    }
    out
}

/// Rows `i0..` of the scores (`s`: rows of h w keys): add the relative-position terms
/// `th[r][qy - ky + h - 1] + tw[r][qx - kx + w - 1]` (as the reference, after the scaled
/// product), then the softmax of each row.
#[inline(always)]
fn rel_softmax_impl(s: &mut [f32], th: &[f32], tw: &[f32], i0: usize, h: usize, w: usize) {
    let n = h * w;
    let (nrh, nrw) = (2 * h - 1, 2 * w - 1);
    for (r, row) in s.chunks_exact_mut(n).enumerate() {
        let gi = i0 + r;
        let (qy, qx) = (gi / w, gi % w);
        let thr = &th[r * nrh..(r + 1) * nrh];
        // tw reversed so that key kx reads element kx (vectorisable).
        let mut twr = [0f32; 128];
        let twr = &mut twr[..w];
        for (kx, t) in twr.iter_mut().enumerate() {
            *t = tw[r * nrw + qx + w - 1 - kx];
        }
        for (ky, seg) in row.chunks_exact_mut(w).enumerate() {
            let a = thr[qy + h - 1 - ky];
            for (x, &t) in seg.iter_mut().zip(twr.iter()) {
                *x = *x + a + t;
            }
        }
        crate::kernels::exp_normalize(row, crate::kernels::max8(row));
    }
}

dispatch!(
    /// See [`rel_softmax_impl`].
    rel_softmax, rel_softmax_avx2, rel_softmax_impl,
    (s: &mut [f32], th: &[f32], tw: &[f32], i0: usize, h: usize, w: usize)
);

/// candle-transformers' / the reference's `window_partition`: zero-pad to a multiple of the
/// window, then (B, h, w, c) -> (B nh nw, ws, ws, c).
fn window_partition(xs: Tensor, ws: usize) -> CResult<(Tensor, (usize, usize))> {
    let (b, h, w, c) = xs.dims4()?;
    let (ph, pw) = ((ws - h % ws) % ws, (ws - w % ws) % ws);
    let xs = if ph > 0 {
        xs.pad_with_zeros(1, 0, ph)?
    } else {
        xs
    };
    let xs = if pw > 0 {
        xs.pad_with_zeros(2, 0, pw)?
    } else {
        xs
    };
    let (hp, wp) = (h + ph, w + pw);
    let win = xs
        .reshape((b, hp / ws, ws, wp / ws, ws, c))?
        .transpose(2, 3)?
        .contiguous()?
        .flatten_to(2)?;
    Ok((win, (hp, wp)))
}

/// The inverse of [`window_partition`], cropping the padding.
fn window_unpartition(
    win: Tensor,
    ws: usize,
    (hp, wp): (usize, usize),
    (h, w): (usize, usize),
) -> CResult<Tensor> {
    let b = win.dim(0)? / (hp * wp / ws / ws);
    let c = win.elem_count() / b / hp / wp;
    let xs = win
        .reshape((b, hp / ws, wp / ws, ws, ws, c))?
        .transpose(2, 3)?
        .contiguous()?
        .reshape((b, hp, wp, c))?;
    let xs = if hp > h { xs.narrow(1, 0, h)? } else { xs };
    if wp > w {
        xs.narrow(2, 0, w)
    } else {
        Ok(xs)
    }
}
