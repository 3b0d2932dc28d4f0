//! The automatic mask generation loop of the reference `SamAutomaticMaskGenerator`
//! (`generate` / `_process_crop` / `_process_batch` / `postprocess_small_regions`) for the
//! paper's setting without crops, behind a [`MaskPredictor`] so that it runs with any model,
//! or with a deterministic stand-in in tests.

use super::geometry::{
    apply_coords, postprocess_logits, preprocess_shape, scaled_grid, IMG_SIZE, LOW_RES,
};
use super::masks::{
    is_box_near_crop_edge, mask_to_box, nms, remove_small_regions, stability_score, BoxXyxy,
    RegionMode,
};
use crate::error::{Result, SegmentError};

/// One prompt's answer: the decoder's three multimask outputs.
pub struct Prediction {
    /// Three 256 x 256 low-resolution logit maps (row-major), in the 1024 x 1024 padded frame.
    pub low_res_logits: [Vec<f32>; 3],
    /// The decoder's predicted IoU of each mask.
    pub iou: [f32; 3],
}

/// A promptable mask model (SAM's prompt encoder + mask decoder on a cached image embedding).
pub trait MaskPredictor {
    /// Masks for single positive point prompts given in the resized encoder-input frame
    /// (`apply_coords` already applied), one [`Prediction`] per point, in order.
    fn predict(&mut self, points: &[[f64; 2]]) -> Result<Vec<Prediction>>;
}

/// Parameters of [`generate_masks`]; defaults are the reference's.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct AmgOptions {
    /// Prompt grid: this many points per side of the image (the paper: 32, 1024 prompts).
    pub points_per_side: usize,
    /// Prompts decoded per call of the predictor (the reference: 64).
    pub points_per_batch: usize,
    /// Keep predicted IoU > this (strict); 0 disables.
    pub pred_iou_thresh: f64,
    /// Keep stability score >= this; 0 disables.
    pub stability_score_thresh: f64,
    /// Logit offset of the stability score: the IoU of the masks thresholded at
    /// `mask_threshold` +- this offset.
    pub stability_score_offset: f32,
    /// Boxes overlapping a better-scored kept box by more than this IoU are dropped.
    pub box_nms_thresh: f64,
    /// Holes and islands below this area (pixels) are removed, then NMS again; 0 disables.
    pub min_mask_region_area: u64,
    /// Logit threshold of the binary mask (the model's `mask_threshold`).
    pub mask_threshold: f32,
}

impl Default for AmgOptions {
    fn default() -> Self {
        Self {
            points_per_side: 32,
            points_per_batch: 64,
            pred_iou_thresh: 0.88,
            stability_score_thresh: 0.95,
            stability_score_offset: 1.0,
            box_nms_thresh: 0.7,
            min_mask_region_area: 0,
            mask_threshold: 0.0,
        }
    }
}

/// One output mask, as the reference's record (`segmentation`, `area`, `bbox`,
/// `predicted_iou`, `point_coords`, `stability_score`), `bbox` kept as x0, y0, x1, y1.
#[derive(Clone, Debug)]
pub struct MaskRecord {
    /// Binary mask, row-major, the original image's height x width.
    pub mask: Vec<bool>,
    /// Pixels in the mask.
    pub area: u64,
    /// Tight bounding box of the mask.
    pub bbox: BoxXyxy,
    /// The model's own estimate of the mask's IoU with the object.
    pub predicted_iou: f64,
    /// IoU of the mask thresholded at the two offsets (see
    /// [`AmgOptions::stability_score_offset`]).
    pub stability_score: f64,
    /// Prompt point in original image pixels (x, y).
    pub point: [f64; 2],
}

/// Where candidates went.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct AmgStats {
    /// Masks the predictor returned (three per prompt).
    pub candidates: u64,
    /// Dropped by [`AmgOptions::pred_iou_thresh`].
    pub dropped_pred_iou: u64,
    /// Dropped by [`AmgOptions::stability_score_thresh`].
    pub dropped_stability: u64,
    /// Dropped for touching a crop edge that is not an image edge (the reference's rule;
    /// never with the single whole-image crop generated here).
    pub dropped_crop_edge: u64,
    /// Dropped by the box non-maximum suppression.
    pub dropped_nms: u64,
    /// Dropped by the second suppression after the small-region clean-up.
    pub dropped_small_region_nms: u64,
    /// Masks returned.
    pub kept: u64,
}

fn check(o: &AmgOptions) -> Result<()> {
    let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
    if o.points_per_batch == 0 {
        return bad("points_per_batch", "must be >= 1".into());
    }
    for (name, v) in [
        ("pred_iou_thresh", o.pred_iou_thresh),
        ("stability_score_thresh", o.stability_score_thresh),
        ("box_nms_thresh", o.box_nms_thresh),
    ] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return bad(name, format!("{v} must be in [0, 1]"));
        }
    }
    if !(o.stability_score_offset.is_finite()
        && o.stability_score_offset >= 0.0
        && o.mask_threshold.is_finite())
    {
        return bad(
            "stability_score_offset",
            format!(
                "{} must be finite and >= 0 (mask threshold {})",
                o.stability_score_offset, o.mask_threshold
            ),
        );
    }
    Ok(())
}

/// What became of one candidate mask.
enum Outcome {
    PredIou,
    Stability,
    CropEdge,
    Keep(MaskRecord),
}

/// Automatic mask generation on one `h` x `w` image whose embedding `predictor` holds: grid
/// prompts in batches, multimask outputs, predicted-IoU filter, stability score on the
/// full-resolution logits, binarisation, boxes, box NMS scored by predicted IoU, then the
/// optional small-region clean-up with its second NMS (scored 1 for unchanged masks, 0 for
/// changed ones, as the reference, so untouched masks win). Masks are upsampled one at a time
/// and filtered at once: the result equals the reference's batch-wise tensors without holding
/// 192 full-resolution logit maps. Returns the masks in the reference's output order
/// (decreasing score of the last NMS).
pub fn generate_masks(
    predictor: &mut dyn MaskPredictor,
    h: usize,
    w: usize,
    o: &AmgOptions,
) -> Result<(Vec<MaskRecord>, AmgStats)> {
    let points = scaled_grid(o.points_per_side, h, w)?;
    generate_masks_at(predictor, h, w, &points, o)
}

/// [`generate_masks`] with the prompts given instead of the n x n grid: `points` (x, y) in
/// image pixel coordinates (the grid's frame: pixel (i, j) spans [j, j + 1) x [i, i + 1)).
/// Used by grainbreak-sam's seed-prompt mode (prompts from the classical pipeline's grains);
/// `o.points_per_side` is then ignored. Every later step is the same.
pub fn generate_masks_at(
    predictor: &mut dyn MaskPredictor,
    h: usize,
    w: usize,
    points: &[[f64; 2]],
    o: &AmgOptions,
) -> Result<(Vec<MaskRecord>, AmgStats)> {
    check(o)?;
    let (ih, iw) = preprocess_shape(h, w, IMG_SIZE)?;
    if let Some(p) = points
        .iter()
        .find(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(SegmentError::InvalidParameter {
            name: "points",
            reason: format!("prompt {p:?} is not finite"),
        });
    }
    let crop_box = [0.0, 0.0, w as f64, h as f64];
    let mut st = AmgStats::default();
    let mut recs: Vec<MaskRecord> = Vec::new();
    for batch in points.chunks(o.points_per_batch) {
        let tp = apply_coords(batch, h, w)?;
        let preds = predictor.predict(&tp)?;
        if preds.len() != batch.len() {
            return Err(SegmentError::InvalidParameter {
                name: "predictor",
                reason: format!("{} predictions for {} points", preds.len(), batch.len()),
            });
        }
        for p in &preds {
            for k in 0..3 {
                if p.low_res_logits[k].len() != LOW_RES * LOW_RES {
                    return Err(SegmentError::InvalidParameter {
                        name: "predictor",
                        reason: format!(
                            "low-res logits of {} values, expected {}",
                            p.low_res_logits[k].len(),
                            LOW_RES * LOW_RES
                        ),
                    });
                }
            }
        }
        // The masks of a batch are post-processed in parallel (upsampling to full resolution,
        // stability, binarisation, box: a few ms each at 1024 x 1024) and collected in prompt
        // order, so the result does not depend on the thread count.
        use rayon::prelude::*;
        let outcomes: Vec<Result<Outcome>> = (0..preds.len() * 3)
            .into_par_iter()
            .map(|j| {
                let (p, k) = (&preds[j / 3], j % 3);
                let piou = p.iou[k] as f64;
                if o.pred_iou_thresh > 0.0 && piou <= o.pred_iou_thresh {
                    return Ok(Outcome::PredIou);
                }
                let logits = postprocess_logits(&p.low_res_logits[k], ih, iw, h, w)?;
                let stab = stability_score(&logits, o.mask_threshold, o.stability_score_offset);
                if o.stability_score_thresh > 0.0 && stab < o.stability_score_thresh {
                    return Ok(Outcome::Stability);
                }
                let mask: Vec<bool> = logits.iter().map(|&v| v > o.mask_threshold).collect();
                let bbox = mask_to_box(&mask, h, w);
                if is_box_near_crop_edge(&bbox, crop_box, crop_box, 20.0) {
                    return Ok(Outcome::CropEdge);
                }
                let area = mask.iter().filter(|&&m| m).count() as u64;
                Ok(Outcome::Keep(MaskRecord {
                    mask,
                    area,
                    bbox,
                    predicted_iou: piou,
                    stability_score: stab,
                    point: batch[j / 3],
                }))
            })
            .collect();
        for r in outcomes {
            st.candidates += 1;
            match r? {
                Outcome::PredIou => st.dropped_pred_iou += 1,
                Outcome::Stability => st.dropped_stability += 1,
                Outcome::CropEdge => st.dropped_crop_edge += 1,
                Outcome::Keep(m) => recs.push(m),
            }
        }
    }
    let boxes: Vec<BoxXyxy> = recs.iter().map(|r| r.bbox).collect();
    let scores: Vec<f64> = recs.iter().map(|r| r.predicted_iou).collect();
    let keep = nms(&boxes, &scores, o.box_nms_thresh)?;
    st.dropped_nms = (recs.len() - keep.len()) as u64;
    let mut slots: Vec<Option<MaskRecord>> = recs.into_iter().map(Some).collect();
    let mut recs: Vec<MaskRecord> = keep.iter().map(|&i| slots[i].take().unwrap()).collect();

    if o.min_mask_region_area > 0 {
        let mut scores = Vec::with_capacity(recs.len());
        for r in recs.iter_mut() {
            let (m, c1) =
                remove_small_regions(&r.mask, h, w, o.min_mask_region_area, RegionMode::Holes);
            let (m, c2) =
                remove_small_regions(&m, h, w, o.min_mask_region_area, RegionMode::Islands);
            if c1 || c2 {
                r.bbox = mask_to_box(&m, h, w);
                r.area = m.iter().filter(|&&v| v).count() as u64;
                r.mask = m;
            }
            scores.push(if c1 || c2 { 0.0 } else { 1.0 });
        }
        let boxes: Vec<BoxXyxy> = recs.iter().map(|r| r.bbox).collect();
        let keep = nms(&boxes, &scores, o.box_nms_thresh)?;
        st.dropped_small_region_nms = (recs.len() - keep.len()) as u64;
        let mut slots: Vec<Option<MaskRecord>> = recs.into_iter().map(Some).collect();
        recs = keep.iter().map(|&i| slots[i].take().unwrap()).collect();
    }
    st.kept = recs.len() as u64;
    Ok((recs, st))
}
