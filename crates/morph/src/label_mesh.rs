//! Per-label surface meshes from a label volume: crop, optional Gaussian pre-smoothing,
//! marching cubes at 0.5, scaling by the voxel spacing (the spam / Sand Atlas recipe).

use crate::error::{check_grid, MorphError};
use crate::marching_cubes::marching_cubes_padded;
use crate::smooth::gaussian_filter;
use crate::TriMesh;

/// Inclusive voxel bounding box (z, y, x) of one label, with its voxel count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabelBox {
    /// The label.
    pub label: u32,
    /// First voxel (z, y, x).
    pub lo: [usize; 3],
    /// Last voxel (z, y, x), inclusive.
    pub hi: [usize; 3],
    /// Voxels of the label.
    pub n_voxels: usize,
}

/// Bounding boxes of every non-zero label, sorted by label: one pass over the volume.
/// Labels up to 2^24 are indexed densely (one slot per label value); larger label values fall
/// back to an ordered map, so sparse huge labels cost no memory.
pub fn label_boxes(labels: &[u32], shape: [usize; 3]) -> Vec<LabelBox> {
    let [_, ny, nx] = shape;
    let max = labels.iter().copied().max().unwrap_or(0);
    let grow = |b: &mut LabelBox, z: usize, y: usize, x0: usize, x1: usize, n: usize| {
        b.lo = [b.lo[0].min(z), b.lo[1].min(y), b.lo[2].min(x0)];
        b.hi = [b.hi[0].max(z), b.hi[1].max(y), b.hi[2].max(x1)];
        b.n_voxels += n;
    };
    // Runs of equal labels along x are handled at once.
    let visit = |f: &mut dyn FnMut(u32, usize, usize, usize, usize)| {
        for (row, line) in labels.chunks(nx).enumerate() {
            let (z, y) = (row / ny, row % ny);
            let mut x = 0;
            while x < nx {
                let l = line[x];
                let start = x;
                while x < nx && line[x] == l {
                    x += 1;
                }
                if l != 0 {
                    f(l, z, y, start, x - 1);
                }
            }
        }
    };
    let new_box = |l: u32, z: usize, y: usize, x0: usize| LabelBox {
        label: l,
        lo: [z, y, x0],
        hi: [z, y, x0],
        n_voxels: 0,
    };
    if max as usize <= 1 << 24 {
        let mut slots: Vec<Option<LabelBox>> = vec![None; max as usize + 1];
        visit(&mut |l, z, y, x0, x1| {
            let b = slots[l as usize].get_or_insert_with(|| new_box(l, z, y, x0));
            grow(b, z, y, x0, x1, x1 - x0 + 1);
        });
        slots.into_iter().flatten().collect()
    } else {
        let mut map: std::collections::BTreeMap<u32, LabelBox> = Default::default();
        visit(&mut |l, z, y, x0, x1| {
            let b = map.entry(l).or_insert_with(|| new_box(l, z, y, x0));
            grow(b, z, y, x0, x1, x1 - x0 + 1);
        });
        map.into_values().collect()
    }
}

/// Margin (voxels) around a crop: the Gaussian kernel radius plus one layer of background,
/// so the smoothed field is exactly what the full volume would give and the surface closes.
pub(crate) fn crop_margin(sigma_vox: f64) -> usize {
    if sigma_vox > 0.0 {
        (4.0 * sigma_vox + 0.5) as usize + 2
    } else {
        1
    }
}

/// The 0/1 mask of `label` inside `bbox` grown by `margin` (out-of-volume voxels are 0), as
/// f32 with its (z, y, x) shape and the volume index of its first voxel (may be negative).
pub(crate) fn crop_mask(
    labels: &[u32],
    shape: [usize; 3],
    bbox: &LabelBox,
    margin: usize,
) -> (Vec<f32>, [usize; 3], [i64; 3]) {
    let lo = bbox.lo.map(|v| v as i64 - margin as i64);
    let cs: [usize; 3] = std::array::from_fn(|k| bbox.hi[k] - bbox.lo[k] + 1 + 2 * margin);
    let mut m = vec![0f32; cs[0] * cs[1] * cs[2]];
    let [_, ny, nx] = shape;
    let w = bbox.hi[2] - bbox.lo[2] + 1;
    for z in bbox.lo[0]..=bbox.hi[0] {
        for y in bbox.lo[1]..=bbox.hi[1] {
            let src = &labels[(z * ny + y) * nx + bbox.lo[2]..][..w];
            let dz = (z as i64 - lo[0]) as usize;
            let dy = (y as i64 - lo[1]) as usize;
            let dst = &mut m[(dz * cs[1] + dy) * cs[2] + margin..][..w];
            // Row-wise compare: vectorised, no per-voxel index arithmetic.
            for (d, &l) in dst.iter_mut().zip(src) {
                *d = (l == bbox.label) as u8 as f32;
            }
        }
    }
    (m, cs, lo)
}

/// Surface mesh of one label in metres, from a crop whose box is known.
/// Returns the mesh and whether smoothing was applied: a grain so small that the smoothed
/// field never reaches 0.5 (e.g. a single voxel at sigma 0.75) is meshed unsmoothed instead
/// of vanishing.
pub(crate) fn mesh_label_box(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    bbox: &LabelBox,
    sigma_vox: f64,
) -> (TriMesh, bool) {
    mesh_label_box_at(labels, shape, spacing_m, bbox, sigma_vox, [0; 3])
}

/// [`mesh_label_box`] of a crop whose voxel (0, 0, 0) is voxel `origin` of the whole volume:
/// the vertices are where the whole volume's meshing puts them, to the bit (the offset is
/// added in integers before the one conversion to metres).
pub(crate) fn mesh_label_box_at(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    bbox: &LabelBox,
    sigma_vox: f64,
    origin: [usize; 3],
) -> (TriMesh, bool) {
    let margin = crop_margin(sigma_vox);
    let (mut mask, cs, lo) = crop_mask(labels, shape, bbox, margin);
    let lo: [i64; 3] = std::array::from_fn(|k| lo[k] + origin[k] as i64);
    let raw = if sigma_vox > 0.0 {
        Some(mask.clone())
    } else {
        None
    };
    gaussian_filter(&mut mask, cs, sigma_vox);
    let mut mesh = marching_cubes_padded(&mask, cs, 0.5);
    let mut smoothed = sigma_vox > 0.0;
    if mesh.triangles.is_empty() {
        if let Some(r) = raw {
            mesh = marching_cubes_padded(&r, cs, 0.5);
            smoothed = false;
        }
    }
    for v in &mut mesh.vertices {
        *v = [
            (v[0] + lo[2] as f64) * spacing_m[2],
            (v[1] + lo[1] as f64) * spacing_m[1],
            (v[2] + lo[0] as f64) * spacing_m[0],
        ];
    }
    (mesh, smoothed)
}

/// Closed, outward-oriented surface mesh (metres) of the voxels equal to `label` in a
/// (z, y, x) label volume: crop with a margin, Gaussian pre-smoothing of the 0/1 mask with
/// `smooth_sigma_vox` (0 = none; spam uses 0.75), marching cubes at level 0.5
/// ([`crate::marching_cubes`]), vertices at (x·sx, y·sy, z·sz) for voxel centres.
/// A grain touching the volume border is closed along the border (as if padded with pore).
pub fn label_to_mesh(
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
    label: u32,
    smooth_sigma_vox: f64,
) -> Result<TriMesh, MorphError> {
    check_grid(labels.len(), shape, spacing_m)?;
    check_sigma(smooth_sigma_vox)?;
    if label == 0 {
        return Err(MorphError::InvalidParameter {
            name: "label",
            reason: "0 is the background".into(),
        });
    }
    let bbox = label_box(labels, shape, label).ok_or(MorphError::EmptyLabel(label))?;
    Ok(mesh_label_box(labels, shape, spacing_m, &bbox, smooth_sigma_vox).0)
}

pub(crate) fn check_sigma(s: f64) -> Result<(), MorphError> {
    if !s.is_finite() || !(0.0..=20.0).contains(&s) {
        return Err(MorphError::InvalidParameter {
            name: "smooth_sigma_vox",
            reason: format!("{s} (expected 0 to 20 voxels)"),
        });
    }
    Ok(())
}

/// Bounding box of one label (None when absent).
pub fn label_box(labels: &[u32], shape: [usize; 3], label: u32) -> Option<LabelBox> {
    let [_, ny, nx] = shape;
    let mut b: Option<LabelBox> = None;
    for (i, _) in labels.iter().enumerate().filter(|(_, &l)| l == label) {
        let p = [i / (ny * nx), (i / nx) % ny, i % nx];
        let bb = b.get_or_insert(LabelBox {
            label,
            lo: p,
            hi: p,
            n_voxels: 0,
        });
        for (k, &c) in p.iter().enumerate() {
            bb.lo[k] = bb.lo[k].min(c);
            bb.hi[k] = bb.hi[k].max(c);
        }
        bb.n_voxels += 1;
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::ball_mask;

    fn sphere_labels(n: usize, r: f64) -> Vec<u32> {
        ball_mask(n, r).into_iter().map(|v| v as u32 * 7).collect()
    }

    #[test]
    fn sphere_r20_unsmoothed_area_matches_scikit_image() {
        // scikit-image 0.25: marching_cubes(np.pad(ball, 1), 0.5) + mesh_surface_area on the
        // x²+y²+z² <= 400 ball gives 5452.9 voxel² (anchors.md); exact sphere 5026.5.
        let l = sphere_labels(48, 20.0);
        let m = label_to_mesh(&l, [48; 3], [1.0; 3], 7, 0.0).unwrap();
        m.check_closed().unwrap();
        let a = m.area();
        eprintln!("unsmoothed area {a}, volume {}", m.signed_volume());
        assert!((a / 5452.9 - 1.0).abs() < 0.01, "area {a}");
    }

    #[test]
    fn sphere_r20_smoothed_area_and_sphericity() {
        let r = 20.0;
        let l = sphere_labels(48, r);
        let m = label_to_mesh(&l, [48; 3], [1.0; 3], 7, 0.75).unwrap();
        m.check_closed().unwrap();
        let (a, v) = (m.area(), m.signed_volume());
        let exact = 4.0 * std::f64::consts::PI * r * r;
        let si = (36.0 * std::f64::consts::PI * v * v).cbrt() / a;
        eprintln!("smoothed area {a} (exact {exact}), volume {v}, SI {si}");
        assert!((a / exact - 1.0).abs() < 0.01, "area {a}");
        assert!((si - 1.0).abs() < 0.01, "SI {si}");
        assert_eq!(m.euler_characteristic(), 2);
    }

    #[test]
    fn spacing_scales_and_border_grain_closes() {
        let n = 10;
        // A 4 x 3 x 2 block in the corner of the volume (touching three faces).
        let mut l = vec![0u32; n * n * n];
        for z in 0..2 {
            for y in 0..3 {
                for x in 0..4 {
                    l[(z * n + y) * n + x] = 3;
                }
            }
        }
        let sp = [2e-6, 3e-6, 5e-6];
        let m = label_to_mesh(&l, [n; 3], sp, 3, 0.0).unwrap();
        m.check_closed().unwrap();
        let (lo, hi) = m.bounds();
        // Unsmoothed extents are the voxel-centre extents plus half a voxel each side.
        for (k, (cnt, s)) in [(4.0, sp[2]), (3.0, sp[1]), (2.0, sp[0])]
            .iter()
            .enumerate()
        {
            assert!((hi[k] - lo[k] - cnt * s).abs() < 1e-15, "axis {k}");
        }
        assert!(matches!(
            label_to_mesh(&l, [n; 3], sp, 4, 0.0),
            Err(MorphError::EmptyLabel(4))
        ));
        assert!(label_to_mesh(&l, [n, n, n + 1], sp, 3, 0.0).is_err());
        assert!(label_to_mesh(&l, [n; 3], [0.0, 1.0, 1.0], 3, 0.0).is_err());
        assert!(label_to_mesh(&l, [n; 3], sp, 3, f64::NAN).is_err());
    }

    #[test]
    fn boxes() {
        let mut l = vec![0u32; 27];
        l[0] = 2;
        l[26] = 2;
        l[13] = 1;
        let b = label_boxes(&l, [3, 3, 3]);
        assert_eq!(b.len(), 2);
        assert_eq!(
            b[0],
            LabelBox {
                label: 1,
                lo: [1, 1, 1],
                hi: [1, 1, 1],
                n_voxels: 1
            }
        );
        assert_eq!(
            b[1],
            LabelBox {
                label: 2,
                lo: [0, 0, 0],
                hi: [2, 2, 2],
                n_voxels: 2
            }
        );
    }
}
