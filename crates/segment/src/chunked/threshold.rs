//! Pass 1: the global threshold from the denoised cores' histograms.

use super::plan::{box_shape, chunks, Chunk};
use super::{copy_box, src_err, BlockSource, ChunkPlan, ChunkProgress};
use crate::error::{Result, SegmentError};
use crate::grey::{check_finite, Grey};
use crate::grid::{relative_spacing, Shape};
use crate::median::median_filter;
use crate::pipeline::{Denoise, SegmentParams, SegmentSummary, Threshold};
use crate::smooth::{bilateral_filter, gaussian_filter, Sigma};
use crate::threshold::{
    class_means, count_interior, otsu_from_histogram, surface_level_from_counts, Binning,
};
use std::collections::HashMap;

/// A denoised box in the type the in-memory pipeline would threshold.
pub(super) enum Denoised<T> {
    Grey(Vec<T>),
    F32(Vec<f32>),
}

pub(super) fn denoise_box<T: Grey>(
    grey: Vec<T>,
    shape: Shape,
    spacing: [f64; 3],
    params: &SegmentParams,
) -> Result<Denoised<T>> {
    Ok(match params.denoise {
        Denoise::None => Denoised::Grey(grey),
        Denoise::Median(size) => Denoised::Grey(median_filter(&grey, shape, size)?),
        Denoise::Gaussian(sigma) => Denoised::F32(gaussian_filter(&grey, shape, spacing, sigma)?),
        Denoise::Bilateral {
            sigma_spatial,
            sigma_range,
        } => Denoised::F32(bilateral_filter(
            &grey,
            shape,
            spacing,
            sigma_spatial,
            sigma_range,
        )?),
    })
}

/// Voxels the denoising filter reaches beyond a voxel (its halo need).
pub(super) fn denoise_reach(params: &SegmentParams, spacing: [f64; 3]) -> usize {
    let (rel, _) = relative_spacing(spacing);
    match params.denoise {
        Denoise::None => 0,
        Denoise::Median(s) => s / 2,
        Denoise::Gaussian(Sigma::Voxels(s)) => s
            .iter()
            .map(|v| (4.0 * v + 0.5) as usize)
            .max()
            .unwrap_or(0),
        Denoise::Gaussian(Sigma::Metres(m)) => (0..3)
            .map(|k| (4.0 * m / spacing[k] + 0.5) as usize)
            .max()
            .unwrap_or(0),
        Denoise::Bilateral { sigma_spatial, .. } => (0..3)
            .map(|k| (4.0 * sigma_spatial / rel[k]).ceil() as usize)
            .max()
            .unwrap_or(0),
    }
}

/// The threshold the in-memory pipeline would compute on the whole denoised volume.
pub(super) fn global_threshold<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    pl: &ChunkPlan,
    reach: usize,
    summary: &mut SegmentSummary,
    progress: ChunkProgress,
) -> Result<f64> {
    if let Threshold::Manual(t) = params.threshold {
        if !t.is_finite() {
            return Err(SegmentError::InvalidParameter {
                name: "threshold",
                reason: format!("{t} is not finite"),
            });
        }
        summary.thresholds = vec![t];
        return Ok(t);
    }
    if let Threshold::OtsuLevel(level) = params.threshold {
        if !(level.is_finite() && level > 0.0 && level < 1.0) {
            return Err(SegmentError::InvalidParameter {
                name: "iso level",
                reason: format!(
                    "{level} must be strictly between 0 (the lower class mean) and 1 (the upper)"
                ),
            });
        }
    }
    let shape = src.shape();
    let cs = chunks(shape, pl.core, reach);
    // Sweep 1: range, and exact integer counts while they stay few.
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut ints: Option<HashMap<i64, u64>> = Some(HashMap::new());
    let mut integer = true;
    for (ci, c) in cs.iter().enumerate() {
        progress("threshold", ci, cs.len());
        let core = denoised_core(src, spacing, params, c)?;
        let (vals, is_int): (Vec<f64>, bool) = match core {
            Denoised::Grey(v) => (v.iter().map(|x| x.to_f64()).collect(), T::INTEGER),
            Denoised::F32(v) => (v.iter().map(|&x| x as f64).collect(), false),
        };
        integer = is_int;
        for &v in &vals {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if let (true, Some(m)) = (is_int, ints.as_mut()) {
            for &v in &vals {
                *m.entry(v as i64).or_default() += 1;
            }
            if m.len() > 1 << 20 {
                ints = None;
            }
        } else {
            ints = None;
        }
    }
    progress("threshold", cs.len(), cs.len());
    if lo == hi {
        return Err(SegmentError::Constant(lo));
    }
    // The in-memory pipeline's bins (`threshold::histogram`).
    let bins = Binning::new(lo, hi, integer);
    let mut counts = vec![0u64; bins.len()];
    if bins.per_integer() {
        for (v, c) in ints.unwrap_or_default() {
            counts[bins.index(v as f64)] += c;
        }
    } else {
        for c in &cs {
            let vals: Vec<f64> = match denoised_core(src, spacing, params, c)? {
                Denoised::Grey(v) => v.iter().map(|x| x.to_f64()).collect(),
                Denoised::F32(v) => v.iter().map(|&x| x as f64).collect(),
            };
            for v in vals {
                counts[bins.index(v)] += 1;
            }
        }
    }
    let centres = bins.centres();
    let otsu = otsu_from_histogram(&counts, &centres);
    if let Threshold::Surface(level) = params.threshold {
        // Sweep 3: the phases' interior histograms, each core with a one-voxel ring of its
        // denoised neighbourhood so that the 3x3x3 test sees what the whole volume shows.
        let mut low = vec![0u64; bins.len()];
        let mut high = vec![0u64; bins.len()];
        let cs1 = chunks(shape, pl.core, reach + 1);
        for c in &cs1 {
            let ring: [usize; 3] = std::array::from_fn(|k| c.lo[k].saturating_sub(1));
            let ring_hi: [usize; 3] = std::array::from_fn(|k| (c.hi[k] + 1).min(shape[k]));
            let ext = Chunk {
                lo: ring,
                hi: ring_hi,
                elo: c.elo,
                ehi: c.ehi,
            };
            let rs = box_shape(ring, ring_hi);
            let lo_in: [usize; 3] = std::array::from_fn(|k| c.lo[k] - ring[k]);
            let hi_in: [usize; 3] = std::array::from_fn(|k| c.hi[k] - ring[k]);
            match denoised_core(src, spacing, params, &ext)? {
                Denoised::Grey(v) => {
                    count_interior(&v, rs, lo_in, hi_in, otsu, &bins, &mut low, &mut high)
                }
                Denoised::F32(v) => {
                    count_interior(&v, rs, lo_in, hi_in, otsu, &bins, &mut low, &mut high)
                }
            }
        }
        let sl = surface_level_from_counts(
            &counts,
            &centres,
            otsu,
            &low,
            &high,
            params.dark_solid,
            level,
        )?;
        summary.thresholds = vec![sl.threshold];
        summary.surface = Some(sl);
        return Ok(sl.threshold);
    }
    Ok(match params.threshold {
        Threshold::OtsuLevel(level) => {
            let f = if params.dark_solid {
                1.0 - level
            } else {
                level
            };
            let (m0, m1) = class_means(&counts, &centres, otsu).ok_or_else(|| {
                SegmentError::InvalidParameter {
                    name: "iso level",
                    reason: "Otsu's split left a class empty".into(),
                }
            })?;
            let t = m0 + f * (m1 - m0);
            summary.thresholds = vec![t];
            summary.class_means = Some((m0, m1));
            t
        }
        _ => {
            summary.thresholds = vec![otsu];
            otsu
        }
    })
}

/// The denoised core of `c` (its halo box read, filtered, cut back to the core).
pub(super) fn denoised_core<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    c: &Chunk,
) -> Result<Denoised<T>> {
    let es = box_shape(c.elo, c.ehi);
    let grey = src.read_box(c.elo, c.ehi).map_err(src_err)?;
    check_finite(&grey)?;
    let off: [usize; 3] = std::array::from_fn(|k| c.lo[k] - c.elo[k]);
    let cut = |lo: [usize; 3]| -> ([usize; 3], [usize; 3]) {
        (lo, std::array::from_fn(|k| lo[k] + c.hi[k] - c.lo[k]))
    };
    let (a, b) = cut(off);
    Ok(match denoise_box(grey, es, spacing, params)? {
        Denoised::Grey(v) => Denoised::Grey(copy_box(&v, es, a, b)),
        Denoised::F32(v) => Denoised::F32(copy_box(&v, es, a, b)),
    })
}
