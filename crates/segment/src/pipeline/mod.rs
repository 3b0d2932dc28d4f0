//! The whole classical pipeline, grey volume -> grain labels, with per-step timings.
//!
//! Defaults (median 3^3, the surface threshold, fill holes, exact EDT, peak_local_max markers at
//! `min_distance` [`DEFAULT_MIN_DISTANCE`], 26-connected watershed of -EDT masked to the solid,
//! then the saddle merge with its ratio chosen from the volume, [`crate::saddle`]): over-seed,
//! then join the pieces whose boundary is a cut through a body rather than a contact; why: see
//! [`crate::saddle`] and bench/segment/README-matrix.md. spam's chain is
//! `Markers::HMaxima { h: 1.0 }` with `merge_over: Some(DEFAULT_MERGE_OVER)` and no saddle merge;
//! the scikit-image chain is `Markers::PeakLocalMax` with `min_distance` 10, 6-connectivity and
//! no merge. Memory (bytes per voxel; the input, b bytes/voxel, is held by the
//! caller): b + b while the median runs; b + b + 3 while the surface threshold runs (the phase
//! side and two buffers for its 3x3x3 minimum and maximum); b + 1 + 4 + 1 while holes are
//! filled (mask, background labels and flags); then, with the grey volume freed as the CLI does ([`solid`] then
//! [`segment_solid`]), mask 1 + EDT 4 + the markers' maximum filter 4 (peak_local_max; h-maxima
//! keeps 1 byte of flags and hash sets), and at the peak, the watershed, mask 1 + EDT 4 + labels 4 plus the flood
//! queues. Measured (whole process, `tests/memory.rs`): 10.0 bytes/voxel on the paper's
//! 90 x 1400 x 1400 scan size (1.76 GB; 10.1 with the former h-maxima default); the crate
//! README has the 1000^3 figure (former default). The percentile
//! normalisation adds 4 bytes/voxel (an f32 copy) while the denoising runs.

use crate::binary::{binary_opening, fill_holes, remove_small_objects};
use crate::edt::distance_transform_edt;
use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, Grey};
use crate::grid::{check_shape, check_spacing, relative_spacing, Connectivity, Shape};
use crate::label::{label, relabel_sequential};
use crate::markers::{h_maxima, label_markers, peak_local_max, peaks_to_labels, PeakOptions};
use crate::median::median_filter;
use crate::normalize::normalize_percentile;
use crate::postprocess::{
    merge_over_segmented, remove_border_labels, remove_small_labels, resplit_under_segmented,
};
use crate::saddle::merge_saddle_auto;
use crate::smooth::{bilateral_filter, gaussian_filter, Sigma};
use crate::threshold::{
    binarize, threshold_multiotsu, threshold_otsu, threshold_otsu_level, threshold_surface,
};
use crate::watershed::{watershed_in_place, WatershedOptions};
use rayon::prelude::*;
use std::time::Instant;

mod params;
pub use params::*;

pub(crate) struct Clock<'a> {
    t: Instant,
    pub(crate) timings: Vec<StepTime>,
    progress: &'a (dyn Fn(&str) + Sync),
}

impl<'a> Clock<'a> {
    pub(crate) fn new(progress: &'a (dyn Fn(&str) + Sync)) -> Self {
        Clock {
            t: Instant::now(),
            timings: Vec::new(),
            progress,
        }
    }
    fn start(&mut self, step: &str) {
        (self.progress)(step);
        self.t = Instant::now();
    }
    fn stop(&mut self, step: &str) {
        self.timings.push(StepTime {
            step: step.to_string(),
            seconds: self.t.elapsed().as_secs_f64(),
        });
    }
}

/// Segments a grey volume into grains. `progress` is called with the name of each step as it
/// starts (for a CLI progress display). Returns the u32 label volume (0 = pore) and a summary.
///
/// The classical pipeline of scikit-image / spam: denoise, threshold (the grains' surface grey
/// value by default, [`crate::threshold::threshold_surface`]; Otsu on request),
/// Euclidean distance transform, markers at its maxima (peak_local_max by default), marker-based
/// watershed on the negated distance (Meyer's flooding), the saddle merge, small-grain clean-up.
///
/// # Examples
///
/// Two bright balls of radius 8 voxels, 6 voxels apart, on a dark background: two grains,
/// each of about (4/3) pi 8^3 = 2145 voxels.
///
/// ```
/// use grainbreak_segment::pipeline::{segment, SegmentParams};
/// let shape = [24, 24, 48];
/// let mut grey = vec![20u8; 24 * 24 * 48];
/// for z in 0..24 {
///     for y in 0..24 {
///         for x in 0..48 {
///             let d = |cx: f64| ((z as f64 - 11.5).powi(2) + (y as f64 - 11.5).powi(2)
///                 + (x as f64 - cx).powi(2)).sqrt();
///             if d(12.0) < 8.0 || d(34.0) < 8.0 {
///                 grey[(z * 24 + y) * 48 + x] = 200;
///             }
///         }
///     }
/// }
/// let (labels, summary) =
///     segment(&grey, shape, [1.0; 3], &SegmentParams::default(), &|_| {}).unwrap();
/// assert_eq!(summary.n_grains, 2);
/// let n1 = labels.iter().filter(|&&l| l == labels[(12 * 24 + 12) * 48 + 12]).count();
/// assert!((n1 as f64 / 2145.0 - 1.0).abs() < 0.05, "{n1}");
/// ```
pub fn segment<T: Grey>(
    grey: &[T],
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<u32>, SegmentSummary)> {
    let mut clock = Clock {
        t: Instant::now(),
        timings: Vec::new(),
        progress,
    };
    let mut summary = SegmentSummary::default();
    let mask = solid_inner(grey, shape, spacing, params, &mut clock, &mut summary)?;
    let labels = mask_to_labels(mask, shape, spacing, params, &mut clock, &mut summary)?;
    summary.timings = clock.timings;
    Ok((labels, summary))
}

/// The solid phase only: normalisation, denoising, threshold and binary clean-up (fill holes,
/// small objects, opening) — the first half of [`segment`]. Connected components of this mask
/// are the "no splitting" baseline.
pub fn solid<T: Grey>(
    grey: &[T],
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<bool>, SegmentSummary)> {
    let mut clock = Clock {
        t: Instant::now(),
        timings: Vec::new(),
        progress,
    };
    let mut summary = SegmentSummary::default();
    let mask = solid_inner(grey, shape, spacing, params, &mut clock, &mut summary)?;
    summary.timings = clock.timings;
    Ok((mask, summary))
}

fn solid_inner<T: Grey>(
    grey: &[T],
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
) -> Result<Vec<bool>> {
    check_shape(grey.len(), shape)?;
    check_spacing(spacing)?;
    check_finite(grey)?;
    let mask = if let Some((lo, hi)) = params.normalize {
        clock.start("normalize");
        let (f, win) = normalize_percentile(grey, lo, hi)?;
        clock.stop("normalize");
        summary.window = Some(win);
        let m = denoise_and_threshold(&f, shape, spacing, params, clock, summary)?;
        // Report thresholds in input units.
        summary.thresholds = summary
            .thresholds
            .iter()
            .map(|t| win.0 + t * (win.1 - win.0))
            .collect();
        summary.class_means = summary
            .class_means
            .map(|(a, b)| (win.0 + a * (win.1 - win.0), win.0 + b * (win.1 - win.0)));
        if let Some(s) = summary.surface.as_mut() {
            s.to_input_units(win);
        }
        m
    } else {
        denoise_and_threshold(grey, shape, spacing, params, clock, summary)?
    };
    clean_mask(mask, shape, spacing, params, clock, summary)
}

/// The solid phase from a trained foreground model ([`crate::pixel_classifier`]) instead of
/// denoising and thresholding, followed by the same binary clean-up as [`solid`] (fill
/// holes, small objects, opening): the recipe for matching a researcher's hand annotation
/// (crate README). `params.normalize`, `denoise`, `threshold` and `dark_solid` are not used;
/// the model carries its own grey normalisation.
pub fn solid_from_model<T: Grey>(
    grey: &[T],
    shape: Shape,
    spacing: [f64; 3],
    model: &crate::pixel_classifier::FgModel,
    params: &SegmentParams,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<bool>, SegmentSummary)> {
    let mut clock = Clock {
        t: Instant::now(),
        timings: Vec::new(),
        progress,
    };
    let mut summary = SegmentSummary::default();
    clock.start("fg_model");
    let mask = model.predict_mask(grey, shape, spacing)?;
    clock.stop("fg_model");
    let mask = clean_mask(mask, shape, spacing, params, &mut clock, &mut summary)?;
    summary.timings = clock.timings;
    Ok((mask, summary))
}

/// The second half of [`segment`]: EDT, markers, watershed and post-processing of a solid mask
/// already produced (and cleaned) by [`solid`], continuing its `summary` (thresholds, timings).
/// Splitting the pipeline here lets a caller free the grey volume before the memory-heavy
/// steps: with the grey volume gone the peak is about 10 bytes per voxel (see the crate
/// README), which is what keeps a 1000^3 volume near 10 GB.
pub fn segment_solid(
    mask: Vec<bool>,
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    mut summary: SegmentSummary,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<u32>, SegmentSummary)> {
    check_shape(mask.len(), shape)?;
    check_spacing(spacing)?;
    let mut clock = Clock {
        t: Instant::now(),
        timings: std::mem::take(&mut summary.timings),
        progress,
    };
    let labels = mask_to_labels(mask, shape, spacing, params, &mut clock, &mut summary)?;
    summary.timings = clock.timings;
    Ok((labels, summary))
}

/// The pipeline from a binary solid mask on (spam's `watershed(binary)`): clean-up, EDT,
/// markers, watershed, post-processing.
pub fn segment_mask(
    mask: Vec<bool>,
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
) -> Result<(Vec<u32>, SegmentSummary)> {
    check_shape(mask.len(), shape)?;
    check_spacing(spacing)?;
    let noop = |_: &str| {};
    let mut clock = Clock {
        t: Instant::now(),
        timings: Vec::new(),
        progress: &noop,
    };
    let mut summary = SegmentSummary::default();
    let mask = clean_mask(mask, shape, spacing, params, &mut clock, &mut summary)?;
    let labels = mask_to_labels(mask, shape, spacing, params, &mut clock, &mut summary)?;
    summary.timings = clock.timings;
    Ok((labels, summary))
}

fn denoise_and_threshold<U: Grey>(
    data: &[U],
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
) -> Result<Vec<bool>> {
    match params.denoise {
        Denoise::None => threshold_step(data, shape, params, clock, summary),
        Denoise::Median(size) => {
            clock.start("median");
            let d = median_filter(data, shape, size)?;
            clock.stop("median");
            threshold_step(&d, shape, params, clock, summary)
        }
        Denoise::Gaussian(sigma) => {
            clock.start("gaussian");
            let d = gaussian_filter(data, shape, spacing, sigma)?;
            clock.stop("gaussian");
            threshold_step(&d, shape, params, clock, summary)
        }
        Denoise::Bilateral {
            sigma_spatial,
            sigma_range,
        } => {
            clock.start("bilateral");
            let d = bilateral_filter(data, shape, spacing, sigma_spatial, sigma_range)?;
            clock.stop("bilateral");
            threshold_step(&d, shape, params, clock, summary)
        }
    }
}

fn threshold_step<U: Grey>(
    data: &[U],
    shape: Shape,
    params: &SegmentParams,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
) -> Result<Vec<bool>> {
    clock.start("threshold");
    let t = match params.threshold {
        Threshold::Surface(level) => {
            let s = threshold_surface(data, shape, params.dark_solid, level)?;
            summary.thresholds = vec![s.threshold];
            summary.surface = Some(s);
            s.threshold
        }
        Threshold::Otsu => {
            let t = threshold_otsu(data)?;
            summary.thresholds = vec![t];
            t
        }
        Threshold::OtsuLevel(level) => {
            // Measured from the pore class: for dark solid, level 1 - f from the dark side.
            let f = if params.dark_solid {
                1.0 - level
            } else {
                level
            };
            let o = threshold_otsu_level(data, f)?;
            summary.thresholds = vec![o.threshold];
            summary.class_means = Some((o.mean_low, o.mean_high));
            o.threshold
        }
        Threshold::MultiOtsu {
            classes,
            solid_from,
        } => {
            if solid_from == 0 || solid_from >= classes {
                return Err(SegmentError::InvalidParameter {
                    name: "solid class",
                    reason: format!(
                        "{solid_from} must be in 1..{classes} (class 0 is the darkest phase)"
                    ),
                });
            }
            let ts = threshold_multiotsu(data, classes, 256)?;
            let t = ts[solid_from - 1];
            summary.thresholds = ts;
            t
        }
        Threshold::Manual(t) => {
            if !t.is_finite() {
                return Err(SegmentError::InvalidParameter {
                    name: "threshold",
                    reason: format!("{t} is not finite"),
                });
            }
            summary.thresholds = vec![t];
            t
        }
    };
    let mut mask = binarize(data, t);
    if params.dark_solid {
        mask.par_iter_mut().for_each(|m| *m = !*m);
    }
    clock.stop("threshold");
    Ok(mask)
}

pub(crate) fn clean_mask(
    mut mask: Vec<bool>,
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
) -> Result<Vec<bool>> {
    let (rel, _) = relative_spacing(spacing);
    if params.fill_holes {
        clock.start("fill_holes");
        summary.holes_filled = fill_holes(&mut mask, shape, Connectivity::Six)?;
        clock.stop("fill_holes");
    }
    if params.min_object_voxels > 1 {
        clock.start("remove_small_objects");
        summary.small_objects_removed = remove_small_objects(
            &mut mask,
            shape,
            params.min_object_voxels,
            params.connectivity,
        )?;
        clock.stop("remove_small_objects");
    }
    if let Some(r) = params.opening_radius {
        clock.start("opening");
        binary_opening(&mut mask, shape, rel, r)?;
        clock.stop("opening");
    }
    let n_solid = mask.par_iter().filter(|&&m| m).count();
    summary.solid_fraction = n_solid as f64 / mask.len() as f64;
    Ok(mask)
}

/// The solid's distance map, its markers and the marker-controlled watershed: `labels` are
/// the flooded markers numbered 1..=n_markers in raster order of their first voxel (solid
/// regions without a marker follow, numbered in raster order too), `neg_dist` the negated
/// distance map the flood ran on. Shared by [`segment`] and the chunked pipeline, which must
/// make the same per-voxel decisions.
pub(crate) struct Flood {
    pub(crate) labels: Vec<u32>,
    pub(crate) neg_dist: Vec<f32>,
    pub(crate) n_markers: u32,
    /// With `want_seeds`: for label l, `seeds[l - 1]` is the raster index of its marker's first
    /// voxel (of its first voxel for a solid region without a marker).
    pub(crate) seeds: Vec<usize>,
}

pub(crate) fn flood(
    mask: &[bool],
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
    want_seeds: bool,
) -> Result<Flood> {
    let (rel, _) = relative_spacing(spacing);
    clock.start("edt");
    let mut dist = distance_transform_edt(mask, shape, rel)?;
    clock.stop("edt");
    if let Some(s) = params.edt_sigma {
        clock.start("edt_smooth");
        dist = gaussian_filter(
            &dist,
            shape,
            rel,
            Sigma::Voxels([s / rel[0], s / rel[1], s / rel[2]]),
        )?;
        // Quantise to 1/64 voxel: a smoothed map has nearly as many distinct values as voxels,
        // which would force the watershed from its per-level queues onto a binary heap (the
        // slower path, see docs/decisions.md, "Measurements behind code choices"); 1/64 voxel is far below any marker or watershed decision that matters.
        dist.par_iter_mut()
            .zip(mask.par_iter())
            .for_each(|(d, &m)| *d = if m { (*d * 64.0).round() / 64.0 } else { 0.0 });
        clock.stop("edt_smooth");
    }
    clock.start("markers");
    let (mut labels, n_markers) = match params.markers {
        Markers::HMaxima { h } => {
            let mk = h_maxima(&dist, Some(mask), shape, h, params.connectivity)?;
            label_markers(&mk, shape, params.connectivity)?
        }
        Markers::PeakLocalMax {
            min_distance,
            exclude_border,
        } => {
            let peaks = peak_local_max(
                &dist,
                Some(mask),
                shape,
                PeakOptions {
                    min_distance,
                    threshold_abs: 0.0,
                    exclude_border,
                },
            )?;
            peaks_to_labels(&peaks, mask.len())?
        }
    };
    let mut seeds = Vec::new();
    if want_seeds {
        seeds = vec![usize::MAX; n_markers as usize];
        for (i, &l) in labels.iter().enumerate() {
            if l != 0 && seeds[l as usize - 1] == usize::MAX {
                seeds[l as usize - 1] = i;
            }
        }
    }
    clock.stop("markers");
    clock.start("watershed");
    dist.par_iter_mut().for_each(|d| *d = -*d);
    watershed_in_place(
        &dist,
        &mut labels,
        Some(mask),
        shape,
        WatershedOptions {
            connectivity: params.connectivity,
            compactness: params.compactness,
            rel_spacing: rel,
        },
    )?;
    clock.stop("watershed");
    // Solid components without a marker (possible with peak_local_max and exclude_border)
    // stay 0 in the flood; give each its own label rather than losing solid.
    let orphan = labels
        .par_iter()
        .zip(mask.par_iter())
        .any(|(&l, &m)| m && l == 0);
    if orphan {
        let rest: Vec<bool> = labels
            .par_iter()
            .zip(mask.par_iter())
            .map(|(&l, &m)| m && l == 0)
            .collect();
        let (extra, k) = label(&rest, shape, params.connectivity)?;
        if n_markers as u64 + k as u64 >= u32::MAX as u64 {
            return Err(SegmentError::LabelOverflow {
                max: u32::MAX as u64 - 1,
            });
        }
        labels
            .par_iter_mut()
            .zip(extra.par_iter())
            .for_each(|(l, &e)| {
                if e != 0 {
                    *l = n_markers + e
                }
            });
        if want_seeds {
            let first = seeds.len();
            seeds.resize(first + k as usize, usize::MAX);
            for (i, &e) in extra.iter().enumerate() {
                if e != 0 && seeds[first + e as usize - 1] == usize::MAX {
                    seeds[first + e as usize - 1] = i;
                }
            }
        }
        summary.warnings.push(format!(
            "{k} solid regions had no marker and became grains of their own"
        ));
    }
    Ok(Flood {
        labels,
        neg_dist: dist,
        n_markers,
        seeds,
    })
}

fn mask_to_labels(
    mask: Vec<bool>,
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
) -> Result<Vec<u32>> {
    let n_solid = mask.par_iter().filter(|&&m| m).count();
    if n_solid == 0 {
        summary
            .warnings
            .push("no solid voxel after thresholding: the output has no grain".into());
        return Ok(vec![0u32; mask.len()]);
    }
    if n_solid == mask.len() {
        summary.warnings.push(
            "no pore voxel: the distance map is undefined, the whole volume is one grain".into(),
        );
        let (lab, n) = label(&mask, shape, params.connectivity)?;
        summary.n_grains = n;
        summary.n_markers = n;
        return Ok(lab);
    }
    let Flood {
        mut labels,
        neg_dist: mut dist,
        n_markers,
        ..
    } = flood(&mask, shape, spacing, params, clock, summary, false)?;
    summary.n_markers = n_markers;
    drop(mask);
    if let Some(m) = params.merge_saddle {
        clock.start("merge_by_saddle");
        dist.par_iter_mut().for_each(|d| *d = -*d);
        let c = merge_saddle_auto(&mut labels, &dist, shape, m.given())?;
        summary.merged += c.merged;
        summary.saddle = Some(c);
        clock.stop("merge_by_saddle");
    }
    drop(dist);
    if let Some(t) = params.merge_over {
        clock.start("merge_over_segmented");
        summary.merged += merge_over_segmented(&mut labels, shape, spacing, t)?;
        clock.stop("merge_over_segmented");
    }
    if let Some(t) = params.resplit_under {
        clock.start("resplit_under_segmented");
        summary.resplit = resplit_under_segmented(
            &mut labels,
            shape,
            spacing,
            t,
            params.resplit_h,
            params.min_grain_voxels,
        )?;
        clock.stop("resplit_under_segmented");
    }
    clock.start("postprocess");
    if params.remove_border {
        summary.border_grains_removed = remove_border_labels(&mut labels, shape)?;
    }
    summary.small_grains_removed = remove_small_labels(&mut labels, params.min_grain_voxels);
    summary.n_grains = relabel_sequential(&mut labels);
    clock.stop("postprocess");
    Ok(labels)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grey volume of `k` touching balls on a line (grey 200 in the balls, 50 outside) with
    /// deterministic noise, and its ground-truth labels.
    fn balls(shape: Shape, centres: &[[f64; 3]], r: f64) -> (Vec<u16>, Vec<u32>) {
        let [nz, ny, nx] = shape;
        let mut grey = vec![0u16; nz * ny * nx];
        let mut gt = vec![0u32; nz * ny * nx];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let i = (z * ny + y) * nx + x;
                    let mut best = (f64::INFINITY, 0);
                    for (k, c) in centres.iter().enumerate() {
                        let d = ((z as f64 - c[0]).powi(2)
                            + (y as f64 - c[1]).powi(2)
                            + (x as f64 - c[2]).powi(2))
                        .sqrt();
                        if d < best.0 {
                            best = (d, k as u32 + 1);
                        }
                    }
                    let noise = ((i as u64 * 2654435761) % 41) as i32 - 20;
                    if best.0 <= r {
                        gt[i] = best.1;
                        grey[i] = (200 + noise) as u16;
                    } else {
                        grey[i] = (50 + noise) as u16;
                    }
                }
            }
        }
        (grey, gt)
    }

    #[test]
    fn touching_balls_are_recovered() {
        let shape = [24, 24, 64];
        let centres = [
            [12.0, 12.0, 11.0],
            [12.0, 12.0, 27.0],
            [12.0, 12.0, 43.0],
            [11.0, 12.0, 56.0],
        ];
        let (grey, gt) = balls(shape, &centres, 8.5);
        for markers in [
            Markers::HMaxima { h: 1.0 },
            Markers::PeakLocalMax {
                min_distance: 5,
                exclude_border: false,
            },
        ] {
            let p = SegmentParams {
                markers,
                ..Default::default()
            };
            let (lab, s) = segment(&grey, shape, [1e-5; 3], &p, &|_| {}).unwrap();
            assert_eq!(s.n_grains, 4, "{markers:?} {s:?}");
            let sc = crate::score::score(&lab, &gt, shape, Default::default()).unwrap();
            assert!(
                sc.ari > 0.95 && sc.frac_iou_gt_09.unwrap() == 1.0,
                "{markers:?} {sc:?}"
            );
            assert!(s.thresholds[0] > 60.0 && s.thresholds[0] < 190.0);
        }
    }

    #[test]
    fn otsu_level_grows_the_solid_and_respects_dark_solid() {
        // Blurred balls: a lower level keeps more of the blurred rim as solid; level 0.5 is
        // Otsu up to a grey level; an inverted scan with dark_solid gives the same solid.
        let shape = [24, 24, 64];
        let centres = [[12.0, 12.0, 14.0], [12.0, 12.0, 34.0], [12.0, 12.0, 52.0]];
        let (sharp, _) = balls(shape, &centres, 8.0);
        let f: Vec<f32> = sharp.iter().map(|&v| v as f32).collect();
        let grey =
            crate::smooth::gaussian_filter(&f, shape, [1.0; 3], Sigma::Voxels([1.5, 1.5, 1.5]))
                .unwrap();
        let run = |g: &[f32], threshold, dark_solid| {
            let p = SegmentParams {
                threshold,
                dark_solid,
                denoise: Denoise::None,
                ..Default::default()
            };
            segment(g, shape, [1.0; 3], &p, &|_| {}).unwrap().1
        };
        let otsu = run(&grey, Threshold::Otsu, false);
        let half = run(&grey, Threshold::OtsuLevel(0.5), false);
        let (m0, m1) = half.class_means.unwrap();
        assert!((half.thresholds[0] - (m0 + m1) / 2.0).abs() < 1e-9);
        assert!((half.thresholds[0] - otsu.thresholds[0]).abs() < 0.05 * (m1 - m0));
        let mut last = 0.0;
        for level in [0.7, 0.5, 0.3, 0.15] {
            let s = run(&grey, Threshold::OtsuLevel(level), false);
            assert!(s.solid_fraction > last, "{level}: {s:?}");
            assert!((s.thresholds[0] - (m0 + level * (m1 - m0))).abs() < 1e-9);
            assert_eq!(s.n_grains, 3, "{level}: {s:?}");
            last = s.solid_fraction;
        }
        let inv: Vec<f32> = grey.iter().map(|&v| 300.0 - v).collect();
        let a = run(&grey, Threshold::OtsuLevel(0.3), false);
        let b = run(&inv, Threshold::OtsuLevel(0.3), true);
        assert!(
            (a.solid_fraction - b.solid_fraction).abs() < 1e-3,
            "{a:?} {b:?}"
        );
        assert_eq!(a.n_grains, b.n_grains);
    }

    #[test]
    fn degenerate_volumes_give_clear_results() {
        let shape = [4, 4, 4];
        // Constant: Otsu cannot work.
        let e = segment(
            &[7u16; 64],
            shape,
            [1.0; 3],
            &SegmentParams::default(),
            &|_| {},
        );
        assert!(matches!(e, Err(SegmentError::Constant(_))));
        // Manual threshold above everything: no solid, no grain, a warning.
        let p = SegmentParams {
            threshold: Threshold::Manual(100.0),
            ..Default::default()
        };
        let (lab, s) = segment(&[7u16; 64], shape, [1.0; 3], &p, &|_| {}).unwrap();
        assert!(lab.iter().all(|&l| l == 0) && s.n_grains == 0 && !s.warnings.is_empty());
        // Everything solid: one grain.
        let p = SegmentParams {
            threshold: Threshold::Manual(1.0),
            ..Default::default()
        };
        let (lab, s) = segment(&[7u16; 64], shape, [1.0; 3], &p, &|_| {}).unwrap();
        assert!(lab.iter().all(|&l| l == 1) && s.n_grains == 1);
        // NaN is rejected.
        let mut f = vec![1.0f32; 64];
        f[9] = f32::NAN;
        assert!(matches!(
            segment(&f, shape, [1.0; 3], &SegmentParams::default(), &|_| {}),
            Err(SegmentError::NonFinite { index: 9, .. })
        ));
        // Empty volume.
        assert!(
            segment::<u8>(&[], [0, 4, 4], [1.0; 3], &SegmentParams::default(), &|_| {}).is_err()
        );
    }

    #[test]
    fn multiotsu_keeps_the_brightest_phase() {
        // Three phases: pore 20, binder 100, grain 220 (a ball).
        let shape = [16, 16, 16];
        let mut g = vec![20u8; 4096];
        for (i, v) in g.iter_mut().enumerate() {
            let (z, y, x) = crate::grid::unravel(i, shape);
            let d =
                ((z as f64 - 8.0).powi(2) + (y as f64 - 8.0).powi(2) + (x as f64 - 8.0).powi(2))
                    .sqrt();
            if d < 5.0 {
                *v = 220;
            } else if x < 4 {
                *v = 100;
            }
        }
        let p = SegmentParams {
            threshold: Threshold::MultiOtsu {
                classes: 3,
                solid_from: 2,
            },
            denoise: Denoise::None,
            ..Default::default()
        };
        let (lab, s) = segment(&g, shape, [1.0; 3], &p, &|_| {}).unwrap();
        assert_eq!(s.n_grains, 1);
        assert!(lab.iter().zip(&g).all(|(&l, &v)| (l != 0) == (v == 220)));
    }
}
