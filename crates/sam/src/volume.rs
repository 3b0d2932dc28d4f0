//! The paper's reconstruction of a whole volume: SAM's automatic mask generation on every
//! z-slice, a label map per slice, z-stitching into 3D grains, optional 3D refinement.
//!
//! Per slice z (independent of every other slice, so the result does not depend on the
//! number of workers): grey values -> 8 bits with ONE percentile window for the whole volume
//! (a per-slice window makes the contrast, and SAM's masks, flicker along z) -> grey
//! replicated to RGB -> image encoder once -> `generate_masks` (n x n grid, multimask,
//! predicted-IoU and stability filters on full-resolution logits, box NMS, optional
//! small-region clean-up) -> `masks_to_labels` (drop pore and oversized masks, small masks
//! painted over large ones, connected pieces, minimum area). Then the slices are stacked and
//! stitched (`grainbreak_segment::stitch::stitch`: one-to-one linking, bridge cuts, gap
//! closing, piece attachment, minimum z-extent) and optionally refined by a 3D seeded
//! watershed with the stitched grains' cores as markers (the solid is the union of the slice
//! labels).

use crate::error::{Result, SamError};
use crate::model::SamModel;
use crate::predictor::CandlePredictor;
use grainbreak_segment::grey::Grey;
use grainbreak_segment::normalize::percentile;
use grainbreak_segment::stitch::amg::generator::{
    generate_masks_at, AmgOptions, AmgStats, MaskPredictor,
};
use grainbreak_segment::stitch::amg::geometry::scaled_grid;
use grainbreak_segment::stitch::amg::geometry::window_to_u8;
use grainbreak_segment::stitch::amg::policy::{masks_to_labels, LabelPolicy, PolicyStats};
use grainbreak_segment::stitch::{
    refine_watershed, stitch, RefineOptions, StitchOptions, StitchReport,
};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Everything [`segment_volume_sam`] needs besides the volume and the model.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SamVolumeOptions {
    /// The automatic mask generator (defaults: the reference's, 32 x 32 points).
    pub amg: AmgOptions,
    /// From overlapping masks to one label map per slice.
    pub policy: LabelPolicy,
    /// z-stitching.
    pub stitch: StitchOptions,
    /// 3D seeded-watershed refinement; `None` skips it.
    pub refine: Option<RefineOptions>,
    /// Percentiles of the whole volume mapped to grey 0 and 255.
    pub window_percentiles: (f64, f64),
    /// Prompts decoded together (memory: about 40 MB each).
    pub decode_batch: usize,
    /// Slices processed at the same time (each holds its own embedding and decoder batch);
    /// 1 runs the slices one after the other with the tensor kernels using all threads.
    pub slice_workers: usize,
    /// Where the prompts go: the n x n grid (the paper) or seed points from a classical
    /// segmentation ([`segment_volume`]'s `seeds`).
    pub prompts: PromptMode,
}

/// Prompt placement per slice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum PromptMode {
    /// `amg.points_per_side`^2 grid points (the reference AMG).
    Grid,
    /// Up to `per_section` points per 2D section of the seed labels, at its distance-map
    /// maxima ([`crate::seeds::seed_points`]).
    Seeds {
        /// Most prompts per grain section.
        per_section: usize,
    },
}

/// What runs the prompts of one slice: the real SAM ([`SamModel`]) or a stand-in
/// ([`crate::oracle::OraclePredictor`] behind [`OracleModel`]).
pub trait SliceModel: Sync {
    /// Name reported in the summary.
    fn name(&self) -> String;
    /// Parameters of the model (0 for a stand-in).
    fn n_params(&self) -> usize;
    /// A predictor holding slice `z`'s image (8-bit grey, `h` x `w`): SAM runs its image
    /// encoder here. Returns it with the seconds spent.
    fn predictor<'s>(
        &'s self,
        z: usize,
        grey_u8: &[u8],
        h: usize,
        w: usize,
        o: &SamVolumeOptions,
    ) -> Result<Box<dyn MaskPredictor + 's>>;
}

impl SliceModel for SamModel {
    fn name(&self) -> String {
        self.spec.name()
    }
    fn n_params(&self) -> usize {
        self.n_params
    }
    fn predictor<'s>(
        &'s self,
        _z: usize,
        grey_u8: &[u8],
        h: usize,
        w: usize,
        o: &SamVolumeOptions,
    ) -> Result<Box<dyn MaskPredictor + 's>> {
        let mut p = CandlePredictor::new(self, o.decode_batch)?;
        p.set_grey(grey_u8, h, w)?;
        Ok(Box::new(p))
    }
}

/// The ideal-SAM stand-in over a ground-truth label volume (`shape` = [nz, ny, nx]).
pub struct OracleModel<'a> {
    /// Ground-truth labels, C order.
    pub truth: &'a [u32],
    /// [nz, ny, nx] of `truth`.
    pub shape: [usize; 3],
}

impl SliceModel for OracleModel<'_> {
    fn name(&self) -> String {
        "oracle (ground-truth sections)".into()
    }
    fn n_params(&self) -> usize {
        0
    }
    fn predictor<'s>(
        &'s self,
        z: usize,
        _grey_u8: &[u8],
        h: usize,
        w: usize,
        _o: &SamVolumeOptions,
    ) -> Result<Box<dyn MaskPredictor + 's>> {
        let [nz, ny, nx] = self.shape;
        if (ny, nx) != (h, w) || z >= nz || self.truth.len() != nz * ny * nx {
            return Err(SamError::InvalidParameter {
                name: "oracle",
                reason: format!("truth of shape {:?} for slice {z} of {h} x {w}", self.shape),
            });
        }
        let p = crate::oracle::OraclePredictor::new(&self.truth[z * h * w..(z + 1) * h * w], h, w)
            .map_err(|e| SamError::InvalidParameter {
                name: "oracle",
                reason: e.to_string(),
            })?;
        Ok(Box::new(p))
    }
}

impl Default for SamVolumeOptions {
    fn default() -> Self {
        Self {
            amg: AmgOptions::default(),
            policy: LabelPolicy::default(),
            stitch: StitchOptions::default(),
            refine: None,
            window_percentiles: (0.5, 99.5),
            decode_batch: 16,
            slice_workers: 1,
            prompts: PromptMode::Grid,
        }
    }
}

/// What happened on one slice.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SliceStats {
    /// Slice index.
    pub z: usize,
    /// Candidates, masks dropped by reason, masks kept by the generator.
    pub amg: AmgStats,
    /// Masks dropped or hidden by the label policy, labels written.
    pub policy: PolicyStats,
    /// Prompts run on this slice.
    pub prompts: usize,
    /// Seconds in the image encoder (the predictor's set-up).
    pub encode_s: f64,
    /// Seconds in AMG: decoder and mask post-processing.
    pub decode_s: f64,
    /// Seconds for the whole slice.
    pub total_s: f64,
}

/// Summary of a volume run (serialises to the JSON of `grainbreak segment --method sam`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SamSummary {
    /// Model name (variant, or the oracle).
    pub model: String,
    /// Parameters of the model.
    pub n_params: usize,
    /// Grey values mapped to 0 and 255.
    pub window: [f64; 2],
    /// The options the run used.
    pub options: SamVolumeOptions,
    /// Per slice, in z order.
    pub slices: Vec<SliceStats>,
    /// Sums over slices.
    pub amg_total: AmgStats,
    /// Sums over slices of the label policy's counts.
    pub policy_total: PolicyStats,
    /// What the z-stitching did.
    pub stitch: StitchReport,
    /// Whether the 3D watershed refinement ran.
    pub refined: bool,
    /// 3D grains in the result.
    pub n_grains: u64,
    /// (step, seconds).
    pub timings: Vec<(String, f64)>,
}

fn add_amg(a: &mut AmgStats, b: &AmgStats) {
    a.candidates += b.candidates;
    a.dropped_pred_iou += b.dropped_pred_iou;
    a.dropped_stability += b.dropped_stability;
    a.dropped_crop_edge += b.dropped_crop_edge;
    a.dropped_nms += b.dropped_nms;
    a.dropped_small_region_nms += b.dropped_small_region_nms;
    a.kept += b.kept;
}

fn add_policy(a: &mut PolicyStats, b: &PolicyStats) {
    a.masks_in += b.masks_in;
    a.dropped_pore += b.dropped_pore;
    a.dropped_too_large += b.dropped_too_large;
    a.hidden += b.hidden;
    a.pieces_too_small += b.pieces_too_small;
    a.labels_out += b.labels_out;
}

/// One slice: window -> encoder -> AMG -> label policy. `seeds`: this slice's seed labels
/// (one value per 2D section) for [`PromptMode::Seeds`].
pub fn segment_slice_sam(
    model: &dyn SliceModel,
    z: usize,
    grey: &[f32],
    (h, w): (usize, usize),
    window: [f32; 2],
    seeds: Option<&[u32]>,
    o: &SamVolumeOptions,
) -> Result<(Vec<u32>, SliceStats)> {
    let t = Instant::now();
    let points = match (o.prompts, seeds) {
        (PromptMode::Grid, _) => scaled_grid(o.amg.points_per_side, h, w)?,
        (PromptMode::Seeds { per_section }, Some(sl)) => {
            crate::seeds::seed_points(sl, h, w, per_section)?
        }
        (PromptMode::Seeds { .. }, None) => {
            return Err(SamError::InvalidParameter {
                name: "prompts",
                reason: "seed prompts need seed labels (a classical segmentation)".into(),
            })
        }
    };
    let u8s = window_to_u8(grey, window[0], window[1])?;
    let mut p = model.predictor(z, &u8s, h, w, o)?;
    let encode_s = t.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (masks, amg) = generate_masks_at(p.as_mut(), h, w, &points, &o.amg)?;
    let decode_s = t1.elapsed().as_secs_f64();
    let (lab, policy) = masks_to_labels(&masks, h, w, Some(grey), &o.policy)?;
    Ok((
        lab,
        SliceStats {
            z,
            amg,
            policy,
            prompts: points.len(),
            encode_s,
            decode_s,
            total_s: t.elapsed().as_secs_f64(),
        },
    ))
}

/// Reconstructs 3D grains from a grey volume (`shape = [nz, ny, nx]`, C order, spacing in
/// metres) with SAM slice by slice. `progress(done, total)` is called after each slice.
/// Returns u32 labels (0 = pore, grains 1..=n) and the summary. A single-slice volume is
/// returned as its slice label map (nothing to stitch).
pub fn segment_volume_sam<T: Grey>(
    grey: &[T],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    model: &SamModel,
    o: &SamVolumeOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Vec<u32>, SamSummary)> {
    segment_volume(grey, shape, spacing_m, model, o, None, progress)
}

/// [`segment_volume_sam`] with any [`SliceModel`] and, for [`PromptMode::Seeds`], the seed
/// labels: a 3D label volume of the same shape (e.g. `grainbreak_segment::segment`'s result)
/// whose 2D connected sections per slice receive the prompts.
pub fn segment_volume<T: Grey>(
    grey: &[T],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    model: &dyn SliceModel,
    o: &SamVolumeOptions,
    seeds: Option<&[u32]>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Vec<u32>, SamSummary)> {
    let [nz, h, w] = shape;
    let plane = h * w;
    if grey.len() != nz * plane || plane == 0 || nz == 0 {
        return Err(SamError::InvalidParameter {
            name: "volume",
            reason: format!("{} voxels for shape {shape:?}", grey.len()),
        });
    }
    if o.slice_workers == 0 {
        return Err(SamError::InvalidParameter {
            name: "slice_workers",
            reason: "must be >= 1".into(),
        });
    }
    let (qlo, qhi) = o.window_percentiles;
    if !(qlo.is_finite() && qhi.is_finite() && 0.0 <= qlo && qlo < qhi && qhi <= 100.0) {
        return Err(SamError::InvalidParameter {
            name: "window_percentiles",
            reason: format!("{qlo}:{qhi} must satisfy 0 <= low < high <= 100"),
        });
    }
    let mut timings = Vec::new();
    let t0 = Instant::now();
    let lo = percentile(grey, qlo)?;
    let hi = percentile(grey, qhi)?;
    if hi <= lo {
        return Err(SamError::InvalidParameter {
            name: "window_percentiles",
            reason: format!(
                "the {qlo} and {qhi} percentiles of the volume are equal ({lo}): no contrast to \
                 segment; widen the window"
            ),
        });
    }
    let window = [lo as f32, hi as f32];
    timings.push(("window".to_string(), t0.elapsed().as_secs_f64()));
    // Seed mode: one value per 2D connected piece of each seed grain's section.
    let sections = match (o.prompts, seeds) {
        (PromptMode::Seeds { .. }, Some(sd)) => {
            if sd.len() != grey.len() {
                return Err(SamError::InvalidParameter {
                    name: "seeds",
                    reason: format!("{} seed labels for shape {shape:?}", sd.len()),
                });
            }
            let t = Instant::now();
            let sec = grainbreak_segment::stitch::label_slice_components(sd, shape, true).map_err(
                |e| SamError::InvalidParameter {
                    name: "seeds",
                    reason: e.to_string(),
                },
            )?;
            timings.push(("seed sections".to_string(), t.elapsed().as_secs_f64()));
            Some(sec)
        }
        (PromptMode::Seeds { .. }, None) => {
            return Err(SamError::InvalidParameter {
                name: "prompts",
                reason: "seed prompts need seed labels (a classical segmentation)".into(),
            })
        }
        (PromptMode::Grid, _) => None,
    };

    let t1 = Instant::now();
    let done = AtomicUsize::new(0);
    let one = |z: usize| -> Result<(Vec<u32>, SliceStats)> {
        let g: Vec<f32> = grey[z * plane..(z + 1) * plane]
            .iter()
            .map(|v| v.to_f64() as f32)
            .collect();
        let sl = sections.as_ref().map(|s| &s[z * plane..(z + 1) * plane]);
        let (lab, st) = segment_slice_sam(model, z, &g, (h, w), window, sl, o)?;
        progress(done.fetch_add(1, Ordering::SeqCst) + 1, nz);
        Ok((lab, st))
    };
    let per_slice: Vec<(Vec<u32>, SliceStats)> = if o.slice_workers == 1 {
        (0..nz).map(one).collect::<Result<_>>()?
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(o.slice_workers)
            .build()
            .map_err(|e| SamError::InvalidParameter {
                name: "slice_workers",
                reason: format!("cannot start {} workers: {e}", o.slice_workers),
            })?;
        pool.install(|| (0..nz).into_par_iter().map(one).collect::<Result<_>>())?
    };
    timings.push(("sam slices".to_string(), t1.elapsed().as_secs_f64()));

    let mut slice_labels = vec![0u32; nz * plane];
    let mut slices = Vec::with_capacity(nz);
    let (mut amg_total, mut policy_total) = (AmgStats::default(), PolicyStats::default());
    for (z, (lab, st)) in per_slice.into_iter().enumerate() {
        slice_labels[z * plane..(z + 1) * plane].copy_from_slice(&lab);
        add_amg(&mut amg_total, &st.amg);
        add_policy(&mut policy_total, &st.policy);
        slices.push(st);
    }

    let t2 = Instant::now();
    let (mut labels, rep) = if nz == 1 {
        let n = slice_labels.iter().cloned().max().unwrap_or(0) as u64;
        let rep = StitchReport {
            n_grains: n,
            n_sections: n,
            sections_per_slice: vec![n],
            grains_per_slice: vec![n],
            ..Default::default()
        };
        (slice_labels.clone(), rep)
    } else {
        stitch(&slice_labels, shape, &o.stitch)?
    };
    timings.push(("stitch".to_string(), t2.elapsed().as_secs_f64()));
    let mut n_grains = rep.n_grains;
    if let Some(r) = &o.refine {
        let t3 = Instant::now();
        let solid: Vec<bool> = slice_labels.iter().map(|&l| l != 0).collect();
        labels = refine_watershed(&labels, &solid, shape, spacing_m, r)?;
        let mut seen = vec![false; labels.iter().cloned().max().unwrap_or(0) as usize + 1];
        labels.iter().for_each(|&l| seen[l as usize] = true);
        n_grains = seen.iter().skip(1).filter(|&&s| s).count() as u64;
        timings.push(("refine".to_string(), t3.elapsed().as_secs_f64()));
    }
    Ok((
        labels,
        SamSummary {
            model: model.name(),
            n_params: model.n_params(),
            window: [lo, hi],
            options: o.clone(),
            slices,
            amg_total,
            policy_total,
            stitch: rep,
            refined: o.refine.is_some(),
            n_grains,
            timings,
        },
    ))
}
