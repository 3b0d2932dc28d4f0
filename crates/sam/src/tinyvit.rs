//! MobileSAM's image encoder (TinyViT-5M, Zhang et al. 2023; Wu et al., "TinyViT", ECCV 2022)
//! on the CPU: the same network and weights as candle-transformers'
//! `segment_anything::tiny_vit`, computed on channel-last contiguous f32 buffers.
//!
//! Why: candle's encoder spends most of its ~9 s per 1024 x 1024 slice outside the matrix
//! products (37 G multiply-adds in all): its element-wise kernels (batch norm as four broadcast
//! ops, GELU, layer norm, softmax, bias adds) run on one thread and each materialises a
//! tensor; window partitioning and the NCHW <-> token transposes copy the activations several
//! times per block; the depthwise convolutions run as one convolution per channel group. Here
//! every stage is one parallel pass over fixed chunks of pixels or attention windows:
//!
//! - batch norms are folded into the preceding convolution (`w' = w g / sqrt(var + eps)`,
//!   `b' = beta - mean g / sqrt(var + eps)`, eval mode, as candle's `forward_t(false)`);
//! - dense convolutions are im2col per chunk of 128 output pixels + one GEMM (the `gemm` crate
//!   candle itself calls), 1 x 1 convolutions a GEMM on the channel-last pixels directly, with
//!   GELU / residual applied while the chunk is in cache;
//! - depthwise 3 x 3 convolutions are a per-output-row loop vectorised over channels;
//! - windowed attention gathers a window (zero padding as the reference), layer-norms it, and
//!   runs qkv, the per-head scores, bias + softmax, values and the projection on that window
//!   alone, in parallel over windows;
//! - the MLP is layer norm -> fc1 -> GELU -> fc2 + residual per chunk of 64 tokens.
//!
//! GELU is candle's tanh approximation (`Tensor::gelu`), the one its TinyViT uses, so the
//! embedding equals candle's to float rounding (tested: `tests/model.rs`); PyTorch's MobileSAM
//! uses the exact erf GELU, a difference inherited from candle and kept so that grainbreak's
//! and candle's results stay comparable.
//!
//! Determinism: chunk and window boundaries are fixed by the network shapes, never by the
//! thread count; each chunk is computed by one thread with single-threaded GEMMs, so the
//! result does not depend on the number of threads.

use crate::kernels::exp_f32;
use crate::kernels::mm;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

/// Output pixels per im2col + GEMM chunk (fixed: determinism).
const CONV_ROWS: usize = 128;
/// Tokens per MLP chunk (fixed: determinism).
const MLP_ROWS: usize = 64;
/// Encoder input side and output grid.
const IMG: usize = 1024;
const OUT_GRID: usize = 64;
const OUT_CH: usize = 256;

fn vec_of(t: Tensor) -> Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

/// Eval-mode batch norm as a per-channel scale and shift (`bn.{weight,bias,running_*}`).
fn bn_fold(vb: &VarBuilder, c: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    let vb = vb.pp("bn");
    let g = vec_of(vb.get(c, "weight")?)?;
    let beta = vec_of(vb.get(c, "bias")?)?;
    let mean = vec_of(vb.get(c, "running_mean")?)?;
    let var = vec_of(vb.get(c, "running_var")?)?;
    let mut s = vec![0f32; c];
    let mut t = vec![0f32; c];
    for i in 0..c {
        let si = g[i] as f64 / (var[i] as f64 + 1e-5).sqrt();
        s[i] = si as f32;
        t[i] = (beta[i] as f64 - mean[i] as f64 * si) as f32;
    }
    Ok((s, t))
}

/// A dense (groups 1) convolution with padding `k / 2`, optionally followed by a folded batch
/// norm. `w` is `(k k cin) x cout` row-major with im2col rows ordered (ky, kx, ci).
struct Dense {
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Dense {
    fn from_raw(raw: &[f32], scale: &[f32], bias: Vec<f32>, dims: (usize, usize, usize)) -> Self {
        let (cin, cout, k) = dims;
        let kk = k * k * cin;
        let mut w = vec![0f32; kk * cout];
        for o in 0..cout {
            for ci in 0..cin {
                for ky in 0..k {
                    for kx in 0..k {
                        let v = raw[((o * cin + ci) * k + ky) * k + kx];
                        w[((ky * k + kx) * cin + ci) * cout + o] = v * scale[o];
                    }
                }
            }
        }
        Dense {
            cin,
            cout,
            k,
            stride: 1,
            w,
            b: bias,
        }
    }

    /// `Conv2dBN` (`c.weight` without bias, then `bn.*`).
    fn conv_bn(vb: &VarBuilder, cin: usize, cout: usize, k: usize, stride: usize) -> Result<Self> {
        let raw = vec_of(vb.pp("c").get((cout, cin, k, k), "weight")?)?;
        let (s, t) = bn_fold(vb, cout)?;
        let mut d = Self::from_raw(&raw, &s, t, (cin, cout, k));
        d.stride = stride;
        Ok(d)
    }

    /// A plain convolution without bias (`weight`), as the neck's.
    fn conv(vb: &VarBuilder, cin: usize, cout: usize, k: usize) -> Result<Self> {
        let raw = vec_of(vb.get((cout, cin, k, k), "weight")?)?;
        Ok(Self::from_raw(
            &raw,
            &vec![1.0; cout],
            vec![0.0; cout],
            (cin, cout, k),
        ))
    }

    fn out_size(&self, h: usize) -> usize {
        let pad = self.k / 2;
        (h + 2 * pad - self.k) / self.stride + 1
    }

    /// Convolves channel-last `x` (`h` x `w` x `cin`); `epi(first_pixel, chunk)` runs on each
    /// finished chunk of output pixels (bias included) while it is in cache.
    fn forward<F>(&self, x: &[f32], h: usize, w: usize, epi: F) -> (Vec<f32>, usize, usize)
    where
        F: Fn(usize, &mut [f32]) + Sync,
    {
        let (ho, wo) = (self.out_size(h), self.out_size(w));
        let (cin, cout, k, s) = (self.cin, self.cout, self.k, self.stride);
        let pad = k / 2;
        let kk = k * k * cin;
        let mut out = vec![0f32; ho * wo * cout];
        out.par_chunks_mut(CONV_ROWS * cout)
            .enumerate()
            .for_each_init(Vec::new, |col: &mut Vec<f32>, (ci, dst)| {
                let p0 = ci * CONV_ROWS;
                let m = dst.len() / cout;
                for r in dst.chunks_exact_mut(cout) {
                    r.copy_from_slice(&self.b);
                }
                if k == 1 && s == 1 {
                    let src = &x[p0 * cin..(p0 + m) * cin];
                    mm(
                        (m, cout, cin),
                        dst,
                        (cout, true),
                        src,
                        (cin, 1),
                        &self.w,
                        (cout, 1),
                    );
                } else {
                    col.resize(m * kk, 0.0);
                    for r in 0..m {
                        let p = p0 + r;
                        let (oy, ox) = (p / wo, p % wo);
                        let row = &mut col[r * kk..(r + 1) * kk];
                        for ky in 0..k {
                            let iy = (oy * s + ky) as isize - pad as isize;
                            for kx in 0..k {
                                let ix = (ox * s + kx) as isize - pad as isize;
                                let seg = &mut row[(ky * k + kx) * cin..][..cin];
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                    let q = (iy as usize * w + ix as usize) * cin;
                                    seg.copy_from_slice(&x[q..q + cin]);
                                } else {
                                    seg.fill(0.0);
                                }
                            }
                        }
                    }
                    mm(
                        (m, cout, kk),
                        dst,
                        (cout, true),
                        col,
                        (kk, 1),
                        &self.w,
                        (cout, 1),
                    );
                }
                epi(p0, dst);
            });
        (out, ho, wo)
    }
}

/// A depthwise 3 x 3 convolution (padding 1) with folded batch norm; `w` is `9 x c`.
struct Depthwise {
    c: usize,
    stride: usize,
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Depthwise {
    fn conv_bn(vb: &VarBuilder, c: usize, stride: usize) -> Result<Self> {
        let raw = vec_of(vb.pp("c").get((c, 1, 3, 3), "weight")?)?;
        let (s, t) = bn_fold(vb, c)?;
        let mut w = vec![0f32; 9 * c];
        for ch in 0..c {
            for j in 0..9 {
                w[j * c + ch] = raw[ch * 9 + j] * s[ch];
            }
        }
        Ok(Self { c, stride, w, b: t })
    }

    /// Channel-last `x` (`h` x `w` x `c`) -> output, GELU after the batch norm if `gelu`.
    fn forward(&self, x: &[f32], h: usize, w: usize, gelu: bool) -> (Vec<f32>, usize, usize) {
        let s = self.stride;
        let (ho, wo) = ((h - 1) / s + 1, (w - 1) / s + 1);
        let c = self.c;
        let mut out = vec![0f32; ho * wo * c];
        out.par_chunks_mut(wo * c)
            .enumerate()
            .for_each(|(oy, row)| {
                dw_row(x, (h, w, c, s), &self.w, &self.b, oy, row, gelu);
            });
        (out, ho, wo)
    }
}

/// Attention of one TinyViT block: layer norm, qkv, per-head softmax(q k^T scale + bias) v,
/// projection; on windows of `ws` x `ws` tokens.
struct Attn {
    c: usize,
    heads: usize,
    kd: usize,
    ws: usize,
    norm_w: Vec<f32>,
    norm_b: Vec<f32>,
    /// `c x 3c`: per head [q (kd) | k (kd) | v (kd)] columns, as candle's reshape reads them.
    wqkv: Vec<f32>,
    bqkv: Vec<f32>,
    /// `c x c`.
    wp: Vec<f32>,
    bp: Vec<f32>,
    /// `heads x n x n` attention biases gathered by relative offset, `n = ws^2`.
    ab: Vec<f32>,
    scale: f32,
}

/// A PyTorch linear `weight (out, in)` as `in x out` row-major, and its bias.
fn linear_t(vb: &VarBuilder, cin: usize, cout: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    let w = vec_of(vb.get((cout, cin), "weight")?)?;
    let b = vec_of(vb.get(cout, "bias")?)?;
    let mut t = vec![0f32; cin * cout];
    for o in 0..cout {
        for i in 0..cin {
            t[i * cout + o] = w[o * cin + i];
        }
    }
    Ok((t, b))
}

fn norm_of(vb: &VarBuilder, c: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    Ok((vec_of(vb.get(c, "weight")?)?, vec_of(vb.get(c, "bias")?)?))
}

impl Attn {
    fn new(vb: &VarBuilder, c: usize, heads: usize, ws: usize) -> Result<Self> {
        let kd = c / heads;
        let (norm_w, norm_b) = norm_of(&vb.pp("norm"), c)?;
        let (wqkv, bqkv) = linear_t(&vb.pp("qkv"), c, 3 * c)?;
        let (wp, bp) = linear_t(&vb.pp("proj"), c, c)?;
        // The reference's offset table: points in row-major window order, offsets
        // (|dx|, |dy|) numbered in order of first appearance.
        let n = ws * ws;
        let mut offsets = std::collections::HashMap::new();
        let mut idxs = Vec::with_capacity(n * n);
        for p1 in 0..n {
            for p2 in 0..n {
                let off = ((p2 / ws).abs_diff(p1 / ws), (p2 % ws).abs_diff(p1 % ws));
                let l = offsets.len();
                idxs.push(*offsets.entry(off).or_insert(l));
            }
        }
        let nb = offsets.len();
        let table = vec_of(vb.get((heads, nb), "attention_biases")?)?;
        let mut ab = vec![0f32; heads * n * n];
        for h in 0..heads {
            for (i, &j) in idxs.iter().enumerate() {
                ab[h * n * n + i] = table[h * nb + j];
            }
        }
        Ok(Self {
            c,
            heads,
            kd,
            ws,
            norm_w,
            norm_b,
            wqkv,
            bqkv,
            wp,
            bp,
            ab,
            scale: (1.0 / (kd as f64).sqrt()) as f32,
        })
    }

    /// `x + attention(x)` on a `r` x `r` token grid, windowed (zero padding to a multiple of
    /// `ws`, padded tokens take part as keys as in the reference).
    fn forward(&self, x: &[f32], r: usize) -> Vec<f32> {
        let (c, ws, kd) = (self.c, self.ws, self.kd);
        let nwin = r.div_ceil(ws);
        let n = ws * ws;
        let c3 = 3 * c;
        let ys: Vec<Vec<f32>> = (0..nwin * nwin)
            .into_par_iter()
            .map(|wi| {
                let (wy, wx) = (wi / nwin, wi % nwin);
                let mut t = vec![0f32; n * c];
                for i in 0..ws {
                    for j in 0..ws {
                        let (y, xx) = (wy * ws + i, wx * ws + j);
                        if y < r && xx < r {
                            t[(i * ws + j) * c..][..c].copy_from_slice(&x[(y * r + xx) * c..][..c]);
                        }
                    }
                }
                layer_norm_rows(&mut t, c, &self.norm_w, &self.norm_b, 1e-5);
                let mut qkv = vec![0f32; n * c3];
                for row in qkv.chunks_exact_mut(c3) {
                    row.copy_from_slice(&self.bqkv);
                }
                mm(
                    (n, c3, c),
                    &mut qkv,
                    (c3, true),
                    &t,
                    (c, 1),
                    &self.wqkv,
                    (c3, 1),
                );
                let mut o = t; // reused: n x c
                let mut s = vec![0f32; n * n];
                for h in 0..self.heads {
                    let q0 = h * 3 * kd;
                    mm(
                        (n, n, kd),
                        &mut s,
                        (n, false),
                        &qkv[q0..],
                        (c3, 1),
                        &qkv[q0 + kd..],
                        (1, c3),
                    );
                    softmax_rows(&mut s, n, self.scale, &self.ab[h * n * n..(h + 1) * n * n]);
                    mm(
                        (n, kd, n),
                        &mut o[h * kd..],
                        (c, false),
                        &s,
                        (n, 1),
                        &qkv[q0 + 2 * kd..],
                        (c3, 1),
                    );
                }
                let mut y = vec![0f32; n * c];
                for row in y.chunks_exact_mut(c) {
                    row.copy_from_slice(&self.bp);
                }
                mm((n, c, c), &mut y, (c, true), &o, (c, 1), &self.wp, (c, 1));
                y
            })
            .collect();
        let mut out = x.to_vec();
        out.par_chunks_mut(ws * r * c)
            .enumerate()
            .for_each(|(wy, band)| {
                for wx in 0..nwin {
                    let y = &ys[wy * nwin + wx];
                    for i in 0..ws {
                        for j in 0..ws {
                            let (gy, gx) = (wy * ws + i, wx * ws + j);
                            if gy < r && gx < r {
                                let d = &mut band[((i * r) + gx) * c..][..c];
                                for (a, &b) in d.iter_mut().zip(&y[(i * ws + j) * c..][..c]) {
                                    *a += b;
                                }
                            }
                        }
                    }
                }
            });
        out
    }
}

/// Layer norm -> fc1 -> GELU -> fc2, added to its input.
struct Mlp {
    c: usize,
    hid: usize,
    norm_w: Vec<f32>,
    norm_b: Vec<f32>,
    w1: Vec<f32>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: Vec<f32>,
}

impl Mlp {
    fn new(vb: &VarBuilder, c: usize, hid: usize) -> Result<Self> {
        let (norm_w, norm_b) = norm_of(&vb.pp("norm"), c)?;
        let (w1, b1) = linear_t(&vb.pp("fc1"), c, hid)?;
        let (w2, b2) = linear_t(&vb.pp("fc2"), hid, c)?;
        Ok(Self {
            c,
            hid,
            norm_w,
            norm_b,
            w1,
            b1,
            w2,
            b2,
        })
    }

    fn forward_residual(&self, x: &mut [f32]) {
        let (c, hid) = (self.c, self.hid);
        x.par_chunks_mut(MLP_ROWS * c).for_each(|dst| {
            let m = dst.len() / c;
            let mut t = dst.to_vec();
            layer_norm_rows(&mut t, c, &self.norm_w, &self.norm_b, 1e-5);
            let mut hbuf = vec![0f32; m * hid];
            for row in hbuf.chunks_exact_mut(hid) {
                row.copy_from_slice(&self.b1);
            }
            mm(
                (m, hid, c),
                &mut hbuf,
                (hid, true),
                &t,
                (c, 1),
                &self.w1,
                (hid, 1),
            );
            gelu_inplace(&mut hbuf);
            // fc2 with its bias, then the residual (candle: x + (fc2(..) + b2)).
            for row in t.chunks_exact_mut(c) {
                row.copy_from_slice(&self.b2);
            }
            mm(
                (m, c, hid),
                &mut t,
                (c, true),
                &hbuf,
                (hid, 1),
                &self.w2,
                (c, 1),
            );
            for (a, &b) in dst.iter_mut().zip(&t) {
                *a += b;
            }
        });
    }
}

/// MBConv: 1x1 expand + GELU, depthwise 3x3 + GELU, 1x1 project, + input, GELU.
struct MbConv {
    conv1: Dense,
    conv2: Depthwise,
    conv3: Dense,
}

impl MbConv {
    fn new(vb: &VarBuilder, c: usize) -> Result<Self> {
        let hid = 4 * c;
        Ok(Self {
            conv1: Dense::conv_bn(&vb.pp("conv1"), c, hid, 1, 1)?,
            conv2: Depthwise::conv_bn(&vb.pp("conv2"), hid, 1)?,
            conv3: Dense::conv_bn(&vb.pp("conv3"), hid, c, 1, 1)?,
        })
    }

    fn forward(&self, x: &[f32], h: usize, w: usize) -> Vec<f32> {
        let (t, _, _) = self.conv1.forward(x, h, w, |_, d| gelu_inplace(d));
        let (t, _, _) = self.conv2.forward(&t, h, w, true);
        let c = self.conv3.cout;
        let (out, _, _) = self.conv3.forward(&t, h, w, |p0, d| {
            add_gelu(d, &x[p0 * c..p0 * c + d.len()]);
        });
        out
    }
}

/// PatchMerging: 1x1 + GELU, depthwise 3x3 (stride 2, or 1 for 320/448/576 outputs) + GELU,
/// 1x1.
struct Merge {
    conv1: Dense,
    conv2: Depthwise,
    conv3: Dense,
}

impl Merge {
    fn new(vb: &VarBuilder, dim: usize, out: usize) -> Result<Self> {
        let stride = if [320, 448, 576].contains(&out) { 1 } else { 2 };
        Ok(Self {
            conv1: Dense::conv_bn(&vb.pp("conv1"), dim, out, 1, 1)?,
            conv2: Depthwise::conv_bn(&vb.pp("conv2"), out, stride)?,
            conv3: Dense::conv_bn(&vb.pp("conv3"), out, out, 1, 1)?,
        })
    }

    fn forward(&self, x: &[f32], h: usize, w: usize) -> (Vec<f32>, usize) {
        let (t, _, _) = self.conv1.forward(x, h, w, |_, d| gelu_inplace(d));
        let (t, ho, wo) = self.conv2.forward(&t, h, w, true);
        let (t, _, _) = self.conv3.forward(&t, ho, wo, |_, _| {});
        (t, ho)
    }
}

/// TinyViT block: windowed attention + residual, depthwise local conv (BN, no activation),
/// MLP + residual.
struct Block {
    attn: Attn,
    local: Depthwise,
    mlp: Mlp,
}

impl Block {
    fn forward(&self, x: &[f32], r: usize) -> Vec<f32> {
        let t = self.attn.forward(x, r);
        let (mut t, _, _) = self.local.forward(&t, r, r, false);
        self.mlp.forward_residual(&mut t);
        t
    }
}

struct Stage {
    res: usize,
    blocks: Vec<Block>,
    downsample: Option<Merge>,
}

/// Channel-wise layer norm of a pixel (`LayerNorm2d`, eps 1e-6).
struct Norm2d {
    w: Vec<f32>,
    b: Vec<f32>,
}

/// MobileSAM's TinyViT-5M encoder with weights under `image_encoder.` of a SAM checkpoint.
pub struct TinyVitCpu {
    pe1: Dense,
    pe2: Dense,
    layer0: Vec<MbConv>,
    layer0_down: Merge,
    stages: Vec<Stage>,
    neck1: Dense,
    ln1: Norm2d,
    neck2: Dense,
    ln2: Norm2d,
}

const EMBED_DIMS: [usize; 4] = [64, 128, 160, 320];
const DEPTHS: [usize; 4] = [2, 2, 6, 2];
const NUM_HEADS: [usize; 4] = [2, 4, 5, 10];
const WINDOWS: [usize; 4] = [7, 7, 14, 7];

impl TinyVitCpu {
    /// Loads the TinyViT-5M weights (`vb` at `image_encoder`); a missing tensor or a wrong
    /// shape is candle's error naming the tensor.
    pub fn new(vb: VarBuilder) -> Result<Self> {
        let pe = vb.pp("patch_embed").pp("seq");
        let pe1 = Dense::conv_bn(&pe.pp("0"), 3, EMBED_DIMS[0] / 2, 3, 2)?;
        let pe2 = Dense::conv_bn(&pe.pp("2"), EMBED_DIMS[0] / 2, EMBED_DIMS[0], 3, 2)?;
        let vl = vb.pp("layers");
        let l0 = vl.pp("0");
        let layer0 = (0..DEPTHS[0])
            .map(|i| MbConv::new(&l0.pp("blocks").pp(i), EMBED_DIMS[0]))
            .collect::<Result<Vec<_>>>()?;
        let layer0_down = Merge::new(&l0.pp("downsample"), EMBED_DIMS[0], EMBED_DIMS[1])?;
        let base = IMG / 4;
        let mut stages = Vec::new();
        for i in 1..EMBED_DIMS.len() {
            let li = vl.pp(i);
            let dim = EMBED_DIMS[i];
            let res = base / (1 << i.min(2));
            let blocks = (0..DEPTHS[i])
                .map(|j| {
                    let b = li.pp("blocks").pp(j);
                    Ok(Block {
                        attn: Attn::new(&b.pp("attn"), dim, NUM_HEADS[i], WINDOWS[i])?,
                        local: Depthwise::conv_bn(&b.pp("local_conv"), dim, 1)?,
                        mlp: Mlp::new(&b.pp("mlp"), dim, 4 * dim)?,
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            let downsample = if i + 1 < EMBED_DIMS.len() {
                Some(Merge::new(&li.pp("downsample"), dim, EMBED_DIMS[i + 1])?)
            } else {
                None
            };
            stages.push(Stage {
                res,
                blocks,
                downsample,
            });
        }
        let last = EMBED_DIMS[3];
        let neck = vb.pp("neck");
        let n2d = |p: &str| -> Result<Norm2d> {
            let (w, b) = norm_of(&neck.pp(p), OUT_CH)?;
            Ok(Norm2d { w, b })
        };
        Ok(Self {
            pe1,
            pe2,
            layer0,
            layer0_down,
            stages,
            neck1: Dense::conv(&neck.pp("0"), last, OUT_CH, 1)?,
            ln1: n2d("1")?,
            neck2: Dense::conv(&neck.pp("2"), OUT_CH, OUT_CH, 3)?,
            ln2: n2d("3")?,
        })
    }

    /// The image embedding `(1, 256, 64, 64)` of a preprocessed `(3, 1024, 1024)` image
    /// (candle's `Sam::preprocess` output: normalised and zero-padded, channel-first).
    pub fn forward(&self, img: &Tensor) -> Result<Tensor> {
        let dims = img.dims();
        if dims != [3, IMG, IMG] {
            candle_core::bail!("TinyViT input must be (3, {IMG}, {IMG}), got {dims:?}");
        }
        let chw = vec_of(img.clone())?;
        let mut x = vec![0f32; IMG * IMG * 3];
        x.par_chunks_mut(IMG * 3).enumerate().for_each(|(y, row)| {
            for xx in 0..IMG {
                for c in 0..3 {
                    row[xx * 3 + c] = chw[(c * IMG + y) * IMG + xx];
                }
            }
        });
        let (x, h, w) = self.pe1.forward(&x, IMG, IMG, |_, d| gelu_inplace(d));
        let (mut x, mut r, _) = self.pe2.forward(&x, h, w, |_, _| {});
        for b in &self.layer0 {
            x = b.forward(&x, r, r);
        }
        (x, r) = self.layer0_down.forward(&x, r, r);
        for st in &self.stages {
            debug_assert_eq!(st.res, r);
            for b in &st.blocks {
                x = b.forward(&x, r);
            }
            if let Some(d) = &st.downsample {
                (x, r) = d.forward(&x, r, r);
            }
        }
        if r != OUT_GRID {
            candle_core::bail!("TinyViT: final grid {r}, expected {OUT_GRID}");
        }
        let (mut x, _, _) = self.neck1.forward(&x, r, r, |_, _| {});
        layer_norm_par(&mut x, &self.ln1);
        let (mut x, _, _) = self.neck2.forward(&x, r, r, |_, _| {});
        layer_norm_par(&mut x, &self.ln2);
        // Channel-last (4096 x 256) -> (1, 256, 64, 64).
        let np = OUT_GRID * OUT_GRID;
        let mut out = vec![0f32; OUT_CH * np];
        out.par_chunks_mut(np).enumerate().for_each(|(c, plane)| {
            for (p, v) in plane.iter_mut().enumerate() {
                *v = x[p * OUT_CH + c];
            }
        });
        Tensor::from_vec(out, (1, OUT_CH, OUT_GRID, OUT_GRID), img.device())
    }
}

fn layer_norm_par(x: &mut [f32], n: &Norm2d) {
    let c = n.w.len();
    x.par_chunks_mut(CONV_ROWS * c)
        .for_each(|ch| layer_norm_rows(ch, c, &n.w, &n.b, 1e-6));
}

// ---- element-wise kernels, compiled plain and with AVX2 (picked at run time) ----

/// candle's tanh GELU, `0.5 x (1 + tanh(u))` with `u = sqrt(2/pi) x (1 + 0.044715 x^2)`,
/// written as `x (1 - 1 / (exp(2u) + 1))` with a vectorisable exp.
#[inline(always)]
fn gelu1(x: f32) -> f32 {
    let c = (2.0f32 / std::f32::consts::PI).sqrt();
    let u = c * x * (1.0 + 0.044715 * x * x);
    0.5 * x * (2.0 - 2.0 / (exp_f32(2.0 * u) + 1.0))
}

#[inline(always)]
fn gelu_inplace_impl(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = gelu1(*x);
    }
}

/// `d = gelu(d + s)` (MBConv's residual tail; candle adds conv output + shortcut).
#[inline(always)]
fn add_gelu_impl(d: &mut [f32], s: &[f32]) {
    for (a, &b) in d.iter_mut().zip(s) {
        *a = gelu1(*a + b);
    }
}

/// Layer norm of each `c`-row of `v` in place (biased variance, eps inside the root).
#[inline(always)]
fn layer_norm_rows_impl(v: &mut [f32], c: usize, w: &[f32], b: &[f32], eps: f32) {
    let n = c as f32;
    for row in v.chunks_exact_mut(c) {
        let mut acc = [0f32; 8];
        let mut it = row.chunks_exact(8);
        for ch in &mut it {
            for (a, &x) in acc.iter_mut().zip(ch) {
                *a += x;
            }
        }
        let mean = (acc.iter().sum::<f32>() + it.remainder().iter().sum::<f32>()) / n;
        let mut acc = [0f32; 8];
        let mut it = row.chunks_exact(8);
        for ch in &mut it {
            for (a, &x) in acc.iter_mut().zip(ch) {
                *a += (x - mean) * (x - mean);
            }
        }
        let rem: f32 = it
            .remainder()
            .iter()
            .map(|&x| (x - mean) * (x - mean))
            .sum();
        let var = (acc.iter().sum::<f32>() + rem) / n;
        let inv = 1.0 / (var + eps).sqrt();
        for ((x, &g), &bb) in row.iter_mut().zip(w).zip(b) {
            *x = (*x - mean) * inv * g + bb;
        }
    }
}

/// Rows of `n` scores: `s scale + ab`, then softmax (max subtracted first, as candle).
#[inline(always)]
fn softmax_rows_impl(s: &mut [f32], n: usize, scale: f32, ab: &[f32]) {
    for (row, br) in s.chunks_exact_mut(n).zip(ab.chunks_exact(n)) {
        for (x, &b) in row.iter_mut().zip(br) {
            *x = *x * scale + b;
        }
        crate::kernels::exp_normalize(row, crate::kernels::max8(row));
    }
}

/// One output row `oy` of a depthwise 3 x 3 convolution (padding 1, stride `s`) on
/// channel-last `x` (`h` x `w` x `c`), bias `b`, optional GELU.
#[inline(always)]
fn dw_row_impl(
    x: &[f32],
    (h, w, c, s): (usize, usize, usize, usize),
    wt: &[f32],
    b: &[f32],
    oy: usize,
    row: &mut [f32],
    gelu: bool,
) {
    let wo = row.len() / c;
    for ox in 0..wo {
        let acc = &mut row[ox * c..(ox + 1) * c];
        acc.copy_from_slice(b);
        for ky in 0..3 {
            let iy = (oy * s + ky) as isize - 1;
            if iy < 0 || iy as usize >= h {
                continue;
            }
            for kx in 0..3 {
                let ix = (ox * s + kx) as isize - 1;
                if ix < 0 || ix as usize >= w {
                    continue;
                }
                let src = &x[(iy as usize * w + ix as usize) * c..][..c];
                let k = &wt[(ky * 3 + kx) * c..][..c];
                for ((a, &v), &kv) in acc.iter_mut().zip(src).zip(k) {
                    *a += v * kv;
                }
            }
        }
        if gelu {
            for a in acc.iter_mut() {
                *a = gelu1(*a);
            }
        }
    }
}

// `dispatch!` (runtime AVX2 dispatch of a kernel) comes from `kernels.rs`.

dispatch!(gelu_inplace, gelu_inplace_avx2, gelu_inplace_impl, (v: &mut [f32]));
dispatch!(add_gelu, add_gelu_avx2, add_gelu_impl, (d: &mut [f32], s: &[f32]));
dispatch!(
    layer_norm_rows,
    layer_norm_rows_avx2,
    layer_norm_rows_impl,
    (v: &mut [f32], c: usize, w: &[f32], b: &[f32], eps: f32)
);
dispatch!(
    softmax_rows,
    softmax_rows_avx2,
    softmax_rows_impl,
    (s: &mut [f32], n: usize, scale: f32, ab: &[f32])
);
dispatch!(
    dw_row,
    dw_row_avx2,
    dw_row_impl,
    (x: &[f32], dims: (usize, usize, usize, usize), wt: &[f32], b: &[f32], oy: usize,
     row: &mut [f32], gelu: bool)
);
