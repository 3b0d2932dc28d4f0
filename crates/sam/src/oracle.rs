//! A deterministic stand-in for SAM that behaves like an ideal model: asked with a point, it
//! answers the true section (from a ground-truth label slice) that contains the point, with a
//! high predicted IoU and saturated logits (stable masks); a point on background gets a low
//! predicted IoU (the ideal model plus a perfect pore filter). Used to measure what the prompt
//! placement alone costs or gains (seed prompts vs the full grid) through the real AMG, label
//! policy and stitching. It measures prompt coverage, not SAM's mask quality.

use grainbreak_segment::stitch::amg::generator::{MaskPredictor, Prediction};
use grainbreak_segment::stitch::amg::geometry::{preprocess_shape, IMG_SIZE, LOW_RES};

/// Oracle over one ground-truth slice (`h` x `w`, row-major labels, 0 = background).
pub struct OraclePredictor<'a> {
    truth: &'a [u32],
    h: usize,
    w: usize,
    /// Prompts answered so far.
    pub prompts: usize,
}

impl<'a> OraclePredictor<'a> {
    /// An oracle over the ground-truth labels `truth` of one `h` x `w` slice (row-major).
    pub fn new(truth: &'a [u32], h: usize, w: usize) -> grainbreak_segment::Result<Self> {
        if truth.len() != h * w || h == 0 || w == 0 {
            return Err(grainbreak_segment::SegmentError::InvalidParameter {
                name: "oracle",
                reason: format!("{} labels for a {h} x {w} slice", truth.len()),
            });
        }
        Ok(Self {
            truth,
            h,
            w,
            prompts: 0,
        })
    }
}

/// Logit magnitude: far from the mask threshold (0) and the stability offset (1).
const L: f32 = 20.0;

impl MaskPredictor for OraclePredictor<'_> {
    fn predict(&mut self, points: &[[f64; 2]]) -> grainbreak_segment::Result<Vec<Prediction>> {
        let (ih, iw) = preprocess_shape(self.h, self.w, IMG_SIZE)?;
        let (sx, sy) = (self.w as f64 / iw as f64, self.h as f64 / ih as f64);
        let at = |x: f64, y: f64| -> u32 {
            let (xi, yi) = (x.floor(), y.floor());
            if xi < 0.0 || yi < 0.0 || xi >= self.w as f64 || yi >= self.h as f64 {
                0
            } else {
                self.truth[yi as usize * self.w + xi as usize]
            }
        };
        let cell = IMG_SIZE as f64 / LOW_RES as f64;
        let mut out = Vec::with_capacity(points.len());
        for p in points {
            self.prompts += 1;
            // Points come in the resized encoder frame.
            let l = at(p[0] * sx, p[1] * sy);
            let mut m = vec![-L; LOW_RES * LOW_RES];
            if l != 0 {
                for v in 0..LOW_RES {
                    let fy = (v as f64 + 0.5) * cell;
                    if fy >= ih as f64 {
                        break;
                    }
                    for u in 0..LOW_RES {
                        let fx = (u as f64 + 0.5) * cell;
                        if fx < iw as f64 && at(fx * sx, fy * sy) == l {
                            m[v * LOW_RES + u] = L;
                        }
                    }
                }
            }
            let iou = if l != 0 { 0.98 } else { 0.05 };
            out.push(Prediction {
                low_res_logits: [m.clone(), m.clone(), m],
                iou: [iou; 3],
            });
        }
        Ok(out)
    }
}

/// Ground-truth grains recovered by a prediction: those whose best-matching predicted grain
/// has IoU > 0.5 (the `frac_iou_gt_05` criterion of `grainbreak score`).
pub fn recovered_grains(
    pred: &[u32],
    gt: &[u32],
) -> grainbreak_segment::Result<std::collections::BTreeSet<u32>> {
    let t = grainbreak_segment::score::contingency(pred, gt)?;
    let mut best: std::collections::BTreeMap<u32, f64> = Default::default();
    for &((p, g), c) in &t.pairs {
        if p == 0 || g == 0 {
            continue;
        }
        let iou = c as f64 / (t.pred_sizes[&p] + t.gt_sizes[&g] - c) as f64;
        let e = best.entry(g).or_insert(0.0);
        *e = e.max(iou);
    }
    Ok(best
        .into_iter()
        .filter(|&(_, v)| v > 0.5)
        .map(|(g, _)| g)
        .collect())
}
