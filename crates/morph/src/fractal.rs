//! Box-counting dimension of every label of a label volume (the per-object driver of
//! [`crate::box_count`]).

use crate::boxcount::{box_count, BoxCountOptions, BoxCountResult};
use crate::error::{check_grid, MorphError};
use crate::label_mesh::{crop_mask, label_boxes, mesh_label_box};
use rayon::prelude::*;

/// Box counting of one label.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LabelBoxCount {
    /// The label.
    pub label: u32,
    /// Its voxels.
    pub n_voxels: usize,
    /// The counts, or why the label could not be counted (e.g. too small for two sizes).
    #[serde(flatten)]
    pub result: Result<BoxCountResult, String>,
}

/// Box-counting dimension of each non-zero label, in parallel, ascending label order.
/// Without `normalise_vox` each label is counted on its own voxels (grid at its bounding box
/// by default). With `normalise_vox = Some(n)` each label is first meshed (marching cubes,
/// unsmoothed: at the original pitch this reproduces the voxels exactly) and re-voxelised with
/// its largest extent spanning `n` voxels, so F_D no longer tracks grain size. `progress` is
/// called once per label as it finishes (from worker threads), e.g. to advance a progress bar.
pub fn box_count_labels(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    opts: &BoxCountOptions,
    normalise_vox: Option<usize>,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<Vec<LabelBoxCount>, MorphError> {
    check_grid(labels.len(), shape, spacing_m)?;
    opts.validate()?;
    if let Some(n) = normalise_vox {
        if !(4..=2048).contains(&n) {
            return Err(MorphError::InvalidParameter {
                name: "normalise",
                reason: format!("{n} voxels across (expected 4 to 2048)"),
            });
        }
    }
    let boxes = label_boxes(labels, shape);
    if boxes.is_empty() {
        return Err(MorphError::EmptyObject);
    }
    Ok(boxes
        .par_iter()
        .map(|b| {
            let result = match normalise_vox {
                Some(n) => {
                    let (mesh, _) = mesh_label_box(labels, shape, spacing_m, b, 0.0);
                    crate::box_count_mesh(&mesh, n, opts)
                }
                None => {
                    let (mask, cs, _) = crop_mask(labels, shape, b, 0);
                    let m8: Vec<u8> = mask.iter().map(|v| (*v > 0.5) as u8).collect();
                    box_count(&m8, cs, opts)
                }
            };
            if let Some(p) = progress {
                p();
            }
            LabelBoxCount {
                label: b.label,
                n_voxels: b.n_voxels,
                result: result.map_err(|e| e.to_string()),
            }
        })
        .collect())
}

/// Mean and standard deviation of `grey` over each non-zero label (ascending label order):
/// (label, voxel count, mean, std). Sums in f64, one pass.
pub fn label_grey_stats(
    labels: &[u32],
    grey: &[f32],
) -> Result<Vec<(u32, usize, f64, f64)>, MorphError> {
    if labels.len() != grey.len() {
        return Err(MorphError::InvalidParameter {
            name: "grey",
            reason: format!(
                "{} grey voxels for {} label voxels",
                grey.len(),
                labels.len()
            ),
        });
    }
    let mut acc: std::collections::BTreeMap<u32, (usize, f64, f64)> = Default::default();
    for (&l, &g) in labels.iter().zip(grey) {
        if l != 0 {
            let e = acc.entry(l).or_default();
            e.0 += 1;
            e.1 += g as f64;
            e.2 += g as f64 * g as f64;
        }
    }
    Ok(acc
        .into_iter()
        .map(|(l, (n, s, s2))| {
            let m = s / n as f64;
            (l, n, m, (s2 / n as f64 - m * m).max(0.0).sqrt())
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_labels_and_normalised() {
        // Label 1: a 32^3 solid cube (F_D 3); label 2: a 32 x 32 plate one voxel thick (2).
        let n = 40;
        let mut l = vec![0u32; n * n * n];
        for z in 0..32 {
            for y in 0..32 {
                for x in 0..32 {
                    l[(z * n + y) * n + x] = 1;
                }
            }
        }
        for y in 0..32 {
            for x in 0..32 {
                l[(36 * n + y) * n + x] = 2;
            }
        }
        let ticks = std::sync::atomic::AtomicUsize::new(0);
        let tick = || {
            ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        let r = box_count_labels(
            &l,
            [n; 3],
            [1.0; 3],
            &BoxCountOptions::default(),
            None,
            Some(&tick),
        )
        .unwrap();
        assert_eq!(ticks.into_inner(), 2);
        assert_eq!(r.len(), 2);
        assert!((r[0].result.as_ref().unwrap().fd - 3.0).abs() < 1e-12);
        assert!((r[1].result.as_ref().unwrap().fd - 2.0).abs() < 1e-12);
        // Re-voxelised at 64 across, the cube is still 3-dimensional.
        let rn = box_count_labels(
            &l,
            [n; 3],
            [1.0; 3],
            &BoxCountOptions::default(),
            Some(64),
            None,
        )
        .unwrap();
        let fd = rn[0].result.as_ref().unwrap().fd;
        assert!((fd - 3.0).abs() < 0.02, "{fd}");
    }

    #[test]
    fn grey_stats() {
        let l = [0, 1, 1, 2];
        let g = [9.0, 1.0, 3.0, 5.0];
        let s = label_grey_stats(&l, &g).unwrap();
        assert_eq!(s, vec![(1, 2, 2.0, 1.0), (2, 1, 5.0, 0.0)]);
        assert!(label_grey_stats(&l, &g[..3]).is_err());
    }
}
