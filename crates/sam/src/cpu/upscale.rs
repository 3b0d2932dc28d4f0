//! The folded first upscaling GEMM ([`Fold`]) and the upscaling tail of one prompt, in
//! bands of 256 pixels from the second GEMM to the written mask pixels.

use super::{Norm, Scratch, BAND};
use crate::consts::{EMBED, TOKENS};
use crate::kernels::Gelu;
use crate::kernels::{dot8, gelu_slice, mm};

/// The first upscaling GEMM `keys2 . U` (4096 x 256 x 256 per prompt, a third of the
/// decoder's multiply-adds) folded through the two layer norms that produce `keys2`.
///
/// With `x0 = src + bo0 + A0 vt0` and `keys1 = norm0(x0)`, `x1 = keys1 + bo1 + A1 vt1` and
/// `keys2 = norm1(x1)` (A the 4096 x 56 attention weights, vt the 56 x 256 token values), a
/// layer norm `(x - mu) / sigma * w + b` followed by a matrix `U` is
/// `(x . diag(w) U - mu 1^T diag(w) U) / sigma + b U`: linear in x up to two per-row scalars.
/// So, with `W1 = diag(w1) U` and `W0' = diag(w0) W1`:
///
/// - `x0 . W0' = src . W0' + bo0 W0' + A0 (vt0 W0')`, where `src . W0'` is the same for all
///   prompts (computed once per image) and `vt0 W0'` is 56 x 256 x 256 per prompt;
/// - `(keys1 + bo1) . W1 = (x0 . W0' - mu0 1^T W0') / sigma0 + (b0 + bo1) W1`;
/// - `x1 . W1 = (keys1 + bo1) . W1 + A1 (vt1 W1)`;
/// - `keys2 . U = (x1 . W1 - mu1 1^T W1) / sigma1 + b1 U`.
///
/// The 4096 x 256 x 256 product becomes two 4096 x 56 x 256 products (116 M instead of 268 M
/// multiply-adds per prompt). The subtraction of `mu 1^T W` is the layer norm's own centring
/// moved after the product, so it loses accuracy only when a token's mean is large against
/// its spread (relative error ~1e-7 |mu| / sigma); the tests compare the result with
/// candle-transformers' decoder.
pub(crate) struct Fold {
    pub(super) w0: Vec<f32>,
    pub(super) c0: Vec<f32>,
    pub(super) e0: Vec<f32>,
    pub(super) f1: Vec<f32>,
    pub(super) w1: Vec<f32>,
    pub(super) c1: Vec<f32>,
    pub(super) d1: Vec<f32>,
}

impl Fold {
    /// `u` (256 x 256) the first upscaling matrix; `n0`, `n1` the image-token layer norms of
    /// layers 0 and 1; `bo0`, `bo1` their image-to-token output biases.
    pub fn new(u: &[f32], n0: &Norm, n1: &Norm, bo0: &[f32], bo1: &[f32]) -> Self {
        let n = EMBED;
        let mut w1 = vec![0f32; n * n];
        let mut w0 = vec![0f32; n * n];
        for c in 0..n {
            for o in 0..n {
                w1[c * n + o] = n1.w[c] * u[c * n + o];
                w0[c * n + o] = n0.w[c] * w1[c * n + o];
            }
        }
        // Row vector times matrix in f64 (constants, computed once).
        let vm = |v: &dyn Fn(usize) -> f64, m: &[f32]| -> Vec<f32> {
            (0..n)
                .map(|o| (0..n).map(|c| v(c) * m[c * n + o] as f64).sum::<f64>() as f32)
                .collect()
        };
        Self {
            c0: vm(&|_| 1.0, &w0),
            e0: vm(&|c| bo0[c] as f64, &w0),
            f1: vm(&|c| n0.b[c] as f64 + bo1[c] as f64, &w1),
            c1: vm(&|_| 1.0, &w1),
            d1: vm(&|c| n1.b[c] as f64, u),
            w0,
            w1,
        }
    }

    /// `src . W0'` (4096 x 256) of one image, in fixed bands of rows (deterministic for any
    /// thread count).
    pub fn image_part(&self, src: &[f32]) -> Vec<f32> {
        rows_times(src, EMBED, &self.w0, EMBED)
    }
}

/// `a (n x k) . w (k x o)` for row-major `a`, `w`, in fixed bands of rows (deterministic for
/// any thread count).
pub(crate) fn rows_times(a: &[f32], k: usize, w: &[f32], o: usize) -> Vec<f32> {
    use rayon::prelude::*;
    let n = a.len() / k;
    let mut out = vec![0f32; n * o];
    out.par_chunks_mut(BAND * o)
        .zip(a.par_chunks(BAND * k))
        .for_each(|(d, a)| {
            let m = a.len() / k;
            mm((m, o, k), d, (o, false), a, (k, 1), w, (o, 1));
        });
    out
}

/// Upscaling weights in GEMM form (see `decoder::convt_as_gemm`).
pub(crate) struct Upscale {
    /// (64), the first convolution's bias (the matrix itself is folded, see [`Fold`]).
    pub b1: Vec<f32>,
    pub ln: Norm,
    /// (64 x 4*32), columns (i2, j2, o).
    pub w2: Vec<f32>,
    /// (32), the second convolution's bias.
    pub b2: Vec<f32>,
}

/// The upscaling of one prompt: its final image tokens (given by their folded first GEMM `y`
/// and layer-norm `stats` from [`i2t_update`], see [`Fold`]) through both transposed
/// convolutions (GEMMs), layer norm, GELUs, and the hypernetwork product with
/// `hyper` (3 x 32), written as three 256 x 256 row-major masks into `out` (pixel shuffle
/// included). Bands of 256 grid pixels go from the first GEMM to the output without leaving
/// the cache.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn upscale_impl(
    y: &[f32],
    stats: &[f32],
    fold: &Fold,
    up: &Upscale,
    hyper: &[f32],
    g: Gelu,
    out: &mut [f32],
    sc: &mut Scratch,
) {
    let (c1, c2) = (EMBED / 4, EMBED / 8);
    const P: usize = 256 * 256;
    for band in 0..TOKENS / BAND {
        // First GEMM from its fold: inv (y - mu c1) + d1, then its bias, layer norm, GELU.
        let rows = &y[band * BAND * EMBED..(band + 1) * BAND * EMBED];
        let mut tmp = [0f32; 64];
        for (pl, (yr, ur)) in rows
            .chunks_exact(EMBED)
            .zip(sc.u1.chunks_exact_mut(EMBED))
            .enumerate()
        {
            let p = band * BAND + pl;
            let (mu, inv) = (stats[2 * p], stats[2 * p + 1]);
            for (ij, (yq, uq)) in yr.chunks_exact(c1).zip(ur.chunks_exact_mut(c1)).enumerate() {
                let cs = &fold.c1[ij * c1..(ij + 1) * c1];
                let ds = &fold.d1[ij * c1..(ij + 1) * c1];
                for ((((t, &v), &c), &d), &b) in tmp.iter_mut().zip(yq).zip(cs).zip(ds).zip(&up.b1)
                {
                    *t = inv * (v - mu * c) + d + b;
                }
                up.ln.apply(&mut tmp[..c1]);
                gelu_slice(uq, &tmp[..c1], g);
            }
        }
        mm(
            (BAND * 4, 4 * c2, c1),
            &mut sc.u2,
            (4 * c2, false),
            &sc.u1,
            (c1, 1),
            &up.w2,
            (4 * c2, 1),
        );
        let mut pre = [0f32; 128];
        let mut act = [0f32; 128];
        // Rows of 4 x 32: one sub-pixel (y, x, i1, j1) and its 4 (i2, j2) outputs.
        for (ql, px4) in sc.u2.chunks_exact(4 * c2).enumerate() {
            for (s4, p) in pre.chunks_exact_mut(c2).enumerate() {
                for ((d, &x), &c) in p.iter_mut().zip(&px4[s4 * c2..]).zip(&up.b2) {
                    *d = x + c;
                }
            }
            gelu_slice(&mut act, &pre, g);
            let q = band * BAND * 4 + ql; // q = ((y * 64 + x) * 2 + i1) * 2 + j1
            let (j1, i1) = (q & 1, (q >> 1) & 1);
            let (x, y) = ((q >> 2) & 63, q >> 8);
            for s4 in 0..4 {
                let (i2, j2) = (s4 >> 1, s4 & 1);
                let pix = (4 * y + 2 * i1 + i2) * 256 + 4 * x + 2 * j1 + j2;
                let a = &act[s4 * c2..(s4 + 1) * c2];
                for k in 0..3 {
                    out[k * P + pix] = dot8(a, &hyper[k * c2..(k + 1) * c2]);
                }
            }
        }
    }
}
