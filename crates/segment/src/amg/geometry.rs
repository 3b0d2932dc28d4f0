//! Point grid and the image/coordinate/mask transforms of the reference Segment Anything
//! predictor (`segment_anything/utils/amg.py::build_point_grid`,
//! `utils/transforms.py::ResizeLongestSide`, `modeling/sam.py::postprocess_masks`).

use crate::error::{Result, SegmentError};

/// Side of the square encoder input (all official SAM and MobileSAM checkpoints).
pub const IMG_SIZE: usize = 1024;
/// Side of the decoder's low-resolution logit map.
pub const LOW_RES: usize = 256;

/// `build_point_grid(n)`: n x n points in [0, 1]^2 at offset 1/(2n), `linspace(offset, 1 -
/// offset, n)` on each axis, as (x, y) with y the outer loop (row-major, as the reference's
/// `stack([tile(x), tile(y)]).reshape(-1, 2)`).
pub fn point_grid(n: usize) -> Result<Vec<[f64; 2]>> {
    if n == 0 || n > 1024 {
        return Err(SegmentError::InvalidParameter {
            name: "points_per_side",
            reason: format!("{n} must be in 1..=1024"),
        });
    }
    let off = 1.0 / (2.0 * n as f64);
    let side: Vec<f64> = (0..n)
        .map(|i| {
            if n == 1 {
                off
            } else {
                off + (1.0 - 2.0 * off) * i as f64 / (n - 1) as f64
            }
        })
        .collect();
    let mut v = Vec::with_capacity(n * n);
    for &y in &side {
        for &x in &side {
            v.push([x, y]);
        }
    }
    Ok(v)
}

/// Grid points scaled to an image of `h` x `w` pixels: (x * w, y * h), as the reference
/// `points_scale = array(cropped_im_size)[None, ::-1]`.
pub fn scaled_grid(n: usize, h: usize, w: usize) -> Result<Vec<[f64; 2]>> {
    Ok(point_grid(n)?
        .into_iter()
        .map(|[x, y]| [x * w as f64, y * h as f64])
        .collect())
}

/// `ResizeLongestSide.get_preprocess_shape`: the (h, w) after scaling the longest side to
/// `long_side`, each rounded as `int(v + 0.5)`.
pub fn preprocess_shape(h: usize, w: usize, long_side: usize) -> Result<(usize, usize)> {
    if h == 0 || w == 0 || long_side == 0 {
        return Err(SegmentError::InvalidParameter {
            name: "image size",
            reason: format!("{h} x {w} -> {long_side} is empty"),
        });
    }
    let scale = long_side as f64 / h.max(w) as f64;
    Ok((
        (h as f64 * scale + 0.5) as usize,
        (w as f64 * scale + 0.5) as usize,
    ))
}

/// `ResizeLongestSide.apply_coords`: (x, y) in the original `h` x `w` image -> the resized
/// encoder-input frame (x * new_w / w, y * new_h / h).
pub fn apply_coords(points: &[[f64; 2]], h: usize, w: usize) -> Result<Vec<[f64; 2]>> {
    let (nh, nw) = preprocess_shape(h, w, IMG_SIZE)?;
    let (sx, sy) = (nw as f64 / w as f64, nh as f64 / h as f64);
    Ok(points.iter().map(|&[x, y]| [x * sx, y * sy]).collect())
}

/// Bilinear resize of a single-channel `h` x `w` map to `oh` x `ow` with half-pixel centres,
/// exactly `torch.nn.functional.interpolate(mode="bilinear", align_corners=False)` without
/// antialiasing (source coordinate `(i + 0.5) * h / oh - 0.5`, clamped at 0, neighbours clamped
/// at the last row/column).
pub fn resize_bilinear(src: &[f32], h: usize, w: usize, oh: usize, ow: usize) -> Result<Vec<f32>> {
    if src.len() != h * w || h == 0 || w == 0 || oh == 0 || ow == 0 {
        return Err(SegmentError::InvalidParameter {
            name: "resize",
            reason: format!("{} values for {h} x {w} -> {oh} x {ow}", src.len()),
        });
    }
    let (ay, ax) = (bilinear_axis(h, oh), bilinear_axis(w, ow));
    let mut out = vec![0f32; oh * ow];
    for (oy, &(y0, y1, ly)) in ay.iter().enumerate() {
        let (r0, r1) = (&src[y0 * w..(y0 + 1) * w], &src[y1 * w..(y1 + 1) * w]);
        for (ox, &(x0, x1, lx)) in ax.iter().enumerate() {
            let top = r0[x0] * (1.0 - lx) + r0[x1] * lx;
            let bot = r1[x0] * (1.0 - lx) + r1[x1] * lx;
            out[oy * ow + ox] = top * (1.0 - ly) + bot * ly;
        }
    }
    Ok(out)
}

/// Source neighbours and weight of each output index of a 1D half-pixel bilinear resize.
fn bilinear_axis(n_in: usize, n_out: usize) -> Vec<(usize, usize, f32)> {
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|i| {
            let s = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
            let i0 = (s.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            (i0, i1, (s - i0 as f64) as f32)
        })
        .collect()
}

/// `Sam.postprocess_masks` for one mask: 256 x 256 low-res logits -> 1024 x 1024 (bilinear),
/// crop to the resized image (`input_h` x `input_w`, i.e. drop the padding), -> the original
/// `h` x `w` (bilinear). All AMG filtering happens on these full-resolution logits.
pub fn postprocess_logits(
    low_res: &[f32],
    input_h: usize,
    input_w: usize,
    h: usize,
    w: usize,
) -> Result<Vec<f32>> {
    if input_h == 0 || input_w == 0 || input_h > IMG_SIZE || input_w > IMG_SIZE {
        return Err(SegmentError::InvalidParameter {
            name: "input size",
            reason: format!("{input_h} x {input_w} outside 1..={IMG_SIZE}"),
        });
    }
    if low_res.len() != LOW_RES * LOW_RES || h == 0 || w == 0 {
        return Err(SegmentError::InvalidParameter {
            name: "resize",
            reason: format!(
                "{} low-res values (expected {}) for an output of {h} x {w}",
                low_res.len(),
                LOW_RES * LOW_RES
            ),
        });
    }
    // The second resize reads at most two rows and two columns of the cropped 1024 map per
    // output pixel: evaluate the first (256 -> 1024) only there, with the same formula in the
    // same order, so the result is bit-identical to the two full resizes, at a fraction of
    // the cost when the slice is smaller than the encoder input (a 1024 x 1024 intermediate
    // for every mask otherwise).
    let (ay2, ax2) = (bilinear_axis(input_h, h), bilinear_axis(input_w, w));
    let needed = |a: &[(usize, usize, f32)], n: usize| -> (Vec<usize>, Vec<usize>) {
        let mut pos = vec![usize::MAX; n];
        let mut list = Vec::new();
        for &(i0, i1, _) in a {
            for i in [i0, i1] {
                if pos[i] == usize::MAX {
                    pos[i] = 0;
                }
            }
        }
        for (i, p) in pos.iter_mut().enumerate() {
            if *p == 0 {
                *p = list.len();
                list.push(i);
            }
        }
        (list, pos)
    };
    let (rows, rpos) = needed(&ay2, input_h);
    let (cols, cpos) = needed(&ax2, input_w);
    let (ay1, ax1) = (
        bilinear_axis(LOW_RES, IMG_SIZE),
        bilinear_axis(LOW_RES, IMG_SIZE),
    );
    let nc = cols.len();
    let mut sub = vec![0f32; rows.len() * nc];
    for (ri, &r) in rows.iter().enumerate() {
        let (y0, y1, ly) = ay1[r];
        let (r0, r1) = (
            &low_res[y0 * LOW_RES..(y0 + 1) * LOW_RES],
            &low_res[y1 * LOW_RES..(y1 + 1) * LOW_RES],
        );
        for (ci, &c) in cols.iter().enumerate() {
            let (x0, x1, lx) = ax1[c];
            let top = r0[x0] * (1.0 - lx) + r0[x1] * lx;
            let bot = r1[x0] * (1.0 - lx) + r1[x1] * lx;
            sub[ri * nc + ci] = top * (1.0 - ly) + bot * ly;
        }
    }
    if (h, w) == (input_h, input_w) {
        // Same size: the second resize is the identity (weights 1 and 0: `v * 1 + u * 0 = v`
        // for finite logits), skip it.
        return Ok(sub);
    }
    let mut out = vec![0f32; h * w];
    for (oy, &(y0, y1, ly)) in ay2.iter().enumerate() {
        let (r0, r1) = (&sub[rpos[y0] * nc..], &sub[rpos[y1] * nc..]);
        for (ox, &(x0, x1, lx)) in ax2.iter().enumerate() {
            let (c0, c1) = (cpos[x0], cpos[x1]);
            let top = r0[c0] * (1.0 - lx) + r0[c1] * lx;
            let bot = r1[c0] * (1.0 - lx) + r1[c1] * lx;
            out[oy * w + ox] = top * (1.0 - ly) + bot * ly;
        }
    }
    Ok(out)
}

/// Pixel normalisation of the reference `Sam.preprocess`: mean and std of ImageNet on the
/// 0-255 scale, per RGB channel.
pub const PIXEL_MEAN: [f32; 3] = [123.675, 116.28, 103.53];
/// See [`PIXEL_MEAN`].
pub const PIXEL_STD: [f32; 3] = [58.395, 57.12, 57.375];

/// Encoder input from an already resized RGB image (`h` x `w` x 3, interleaved, 0-255):
/// (v - mean) / std per channel, zero padding to the bottom/right of 1024 x 1024, channel-first
/// layout (3 x 1024 x 1024), as `Sam.preprocess`.
pub fn normalize_and_pad(rgb: &[u8], h: usize, w: usize) -> Result<Vec<f32>> {
    if rgb.len() != h * w * 3 || h > IMG_SIZE || w > IMG_SIZE || h == 0 || w == 0 {
        return Err(SegmentError::InvalidParameter {
            name: "image",
            reason: format!(
                "{} bytes for {h} x {w} x 3 (at most {IMG_SIZE} per side)",
                rgb.len()
            ),
        });
    }
    let mut out = vec![0f32; 3 * IMG_SIZE * IMG_SIZE];
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                out[(c * IMG_SIZE + y) * IMG_SIZE + x] =
                    (rgb[(y * w + x) * 3 + c] as f32 - PIXEL_MEAN[c]) / PIXEL_STD[c];
            }
        }
    }
    Ok(out)
}

/// Maps a grey slice to 8 bits with ONE window for the whole volume (`lo`, `hi`, e.g. the
/// 0.5 and 99.5 percentiles of the volume): a per-slice window would make the contrast, and so
/// SAM's masks, flicker from slice to slice. Values are clamped, rounded to nearest.
pub fn window_to_u8(grey: &[f32], lo: f32, hi: f32) -> Result<Vec<u8>> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
        return Err(SegmentError::InvalidParameter {
            name: "window",
            reason: format!("[{lo}, {hi}] must be finite with hi > lo"),
        });
    }
    grey.iter()
        .enumerate()
        .map(|(i, &v)| {
            if !v.is_finite() {
                return Err(SegmentError::NonFinite {
                    index: i,
                    value: v as f64,
                });
            }
            Ok(((v - lo) / (hi - lo) * 255.0).round().clamp(0.0, 255.0) as u8)
        })
        .collect()
}
