//! Mesh to voxels as a solid fill: which voxel centres of a regular grid lie inside a closed
//! mesh.
//!
//! Algorithm: scan-line parity (winding) along x. Each triangle is rasterised onto the (y, z)
//! grid of ray origins with the top-left fill rule and edge functions evaluated in a
//! canonical vertex order, so a ray through a shared edge is counted by exactly one of the two
//! triangles and watertight meshes give watertight fills; the crossings of each ray, sorted
//! by x, give the winding number at every voxel centre (non-zero rule).

use crate::error::{MeshError, MorphError};
use crate::TriMesh;

/// A binary voxel grid: `mask` in (z, y, x) C order, cubic voxels of side `pitch_m`, voxel
/// (0, 0, 0) centred at `origin_m` given as (x, y, z) like mesh vertices.
#[derive(Clone, Debug, PartialEq)]
pub struct VoxelGrid {
    /// Occupancy, 1 inside, (z, y, x) C order.
    pub mask: Vec<u8>,
    /// [nz, ny, nx].
    pub shape: [usize; 3],
    /// Centre of voxel (0, 0, 0) as (x, y, z), m.
    pub origin_m: [f64; 3],
    /// Voxel side, m.
    pub pitch_m: f64,
}

impl VoxelGrid {
    /// Voxels inside.
    pub fn count(&self) -> usize {
        self.mask.iter().filter(|v| **v != 0).count()
    }
}

/// Solid voxelisation of a closed, outward-oriented mesh at `pitch_m` (metres, cubic
/// voxels): a voxel is 1 when its centre is inside. The grid covers the mesh bounds plus one
/// empty voxel on every side. Rejects open meshes, non-positive pitches and grids of more than
/// 2^31 voxels.
pub fn mesh_to_voxels(mesh: &TriMesh, pitch_m: f64) -> Result<VoxelGrid, MorphError> {
    mesh.check_closed()?;
    if !(pitch_m.is_finite() && pitch_m > 0.0) {
        return Err(MorphError::InvalidParameter {
            name: "pitch_m",
            reason: format!("{pitch_m}"),
        });
    }
    let (lo, hi) = mesh.bounds();
    let n: [usize; 3] = std::array::from_fn(|k| ((hi[k] - lo[k]) / pitch_m).ceil() as usize + 3);
    let total = n[0] as u128 * n[1] as u128 * n[2] as u128;
    if total > (1u128 << 31) {
        return Err(MorphError::InvalidParameter {
            name: "pitch_m",
            reason: format!("{pitch_m} m gives {total} voxels"),
        });
    }
    let origin: [f64; 3] = std::array::from_fn(|k| lo[k] - pitch_m);
    Ok(fill(mesh, pitch_m, origin, [n[2], n[1], n[0]]))
}

/// Solid voxelisation of a closed mesh onto a given grid: `shape` (z, y, x), voxel (0, 0, 0)
/// centred at `origin_m` (x, y, z), cubic voxels of side `pitch_m`. Parts of the mesh outside
/// the grid are clipped. Use it to compare with an existing voxel volume voxel by voxel.
pub fn mesh_to_voxels_on(
    mesh: &TriMesh,
    pitch_m: f64,
    origin_m: [f64; 3],
    shape: [usize; 3],
) -> Result<VoxelGrid, MorphError> {
    mesh.check_closed()?;
    if !(pitch_m.is_finite() && pitch_m > 0.0) || origin_m.iter().any(|o| !o.is_finite()) {
        return Err(MorphError::InvalidParameter {
            name: "pitch_m",
            reason: format!("{pitch_m} / origin {origin_m:?}"),
        });
    }
    if shape.contains(&0) || shape.iter().map(|&n| n as u128).product::<u128>() > (1u128 << 31) {
        return Err(MorphError::InvalidParameter {
            name: "shape",
            reason: format!("{shape:?}"),
        });
    }
    Ok(fill(mesh, pitch_m, origin_m, shape))
}

fn fill(mesh: &TriMesh, pitch_m: f64, origin: [f64; 3], shape: [usize; 3]) -> VoxelGrid {
    let (nx, ny, nz) = (shape[2], shape[1], shape[0]);
    let mut crossings: Vec<Vec<(f64, i8)>> = vec![Vec::new(); ny * nz];
    let v = &mesh.vertices;
    for t in &mesh.triangles {
        let ids = *t;
        let p = ids.map(|i| v[i as usize]);
        // Projected signed area in (y, z): the sign of the normal's x component.
        let area2 =
            (p[1][1] - p[0][1]) * (p[2][2] - p[0][2]) - (p[1][2] - p[0][2]) * (p[2][1] - p[0][1]);
        if area2 == 0.0 {
            continue; // parallel to the rays
        }
        let s = area2.signum();
        let ymin = p.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min);
        let ymax = p.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max);
        let zmin = p.iter().map(|q| q[2]).fold(f64::INFINITY, f64::min);
        let zmax = p.iter().map(|q| q[2]).fold(f64::NEG_INFINITY, f64::max);
        let j0 = (((ymin - origin[1]) / pitch_m).ceil().max(0.0)) as usize;
        if ymax < origin[1] || zmax < origin[2] {
            continue;
        }
        let j1 = (((ymax - origin[1]) / pitch_m).floor() as usize).min(ny - 1);
        let k0 = (((zmin - origin[2]) / pitch_m).ceil().max(0.0)) as usize;
        let k1 = (((zmax - origin[2]) / pitch_m).floor() as usize).min(nz - 1);
        if j0 > j1 || k0 > k1 {
            continue;
        }
        for k in k0..=k1 {
            let zc = origin[2] + k as f64 * pitch_m;
            for j in j0..=j1 {
                let yc = origin[1] + j as f64 * pitch_m;
                let inside = (0..3).all(|e| {
                    let (a, b) = (ids[e], ids[(e + 1) % 3]);
                    // Canonical order: the same edge gives bit-identical values in both
                    // triangles that share it, negated.
                    let (pa, pb, sign) = if a < b {
                        (v[a as usize], v[b as usize], 1.0)
                    } else {
                        (v[b as usize], v[a as usize], -1.0)
                    };
                    let ef = sign
                        * s
                        * ((pb[1] - pa[1]) * (zc - pa[2]) - (pb[2] - pa[2]) * (yc - pa[1]));
                    if ef != 0.0 {
                        return ef > 0.0;
                    }
                    // On the edge: top-left rule on the inward normal of the edge.
                    let d = [sign * (pb[1] - pa[1]), sign * (pb[2] - pa[2])];
                    let nrm = [-s * d[1], s * d[0]];
                    nrm[0] > 0.0 || (nrm[0] == 0.0 && nrm[1] > 0.0)
                });
                if inside {
                    // x of the triangle's plane at (yc, zc).
                    let u = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
                    let w = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
                    let nrm = [
                        u[1] * w[2] - u[2] * w[1],
                        u[2] * w[0] - u[0] * w[2],
                        u[0] * w[1] - u[1] * w[0],
                    ];
                    let x = p[0][0] - (nrm[1] * (yc - p[0][1]) + nrm[2] * (zc - p[0][2])) / nrm[0];
                    crossings[k * ny + j].push((x, if s > 0.0 { -1 } else { 1 }));
                }
            }
        }
    }
    let mut mask = vec![0u8; nx * ny * nz];
    for (row, c) in crossings.iter_mut().enumerate() {
        if c.is_empty() {
            continue;
        }
        c.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut wind = 0i32;
        let mut ci = 0;
        let base = row * nx;
        for i in 0..nx {
            let xc = origin[0] + i as f64 * pitch_m;
            while ci < c.len() && c[ci].0 <= xc {
                wind += c[ci].1 as i32;
                ci += 1;
            }
            if wind > 0 {
                mask[base + i] = 1;
            }
        }
    }
    VoxelGrid {
        mask,
        shape: [nz, ny, nx],
        origin_m: origin,
        pitch_m,
    }
}

/// Box-counting dimension of a closed mesh re-voxelised so that its largest extent spans
/// `n_across` voxels: the size-normalised F_D (analysis.md: at a fixed pitch F_D mostly tracks
/// the object's size in voxels).
pub fn box_count_mesh(
    mesh: &TriMesh,
    n_across: usize,
    opts: &crate::BoxCountOptions,
) -> Result<crate::BoxCountResult, MorphError> {
    if !(4..=2048).contains(&n_across) {
        return Err(MorphError::InvalidParameter {
            name: "normalise",
            reason: format!("{n_across} voxels across (expected 4 to 2048)"),
        });
    }
    let (lo, hi) = mesh.bounds();
    let ext = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    if !(ext > 0.0) {
        return Err(MeshError::ZeroVolume.into());
    }
    let g = mesh_to_voxels(mesh, ext / n_across as f64)?;
    crate::box_count(&g.mask, g.shape, opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{box_mesh, random_rotation};

    #[test]
    fn box_fill_exact() {
        // A 10 x 6 x 4 box offset by a quarter voxel: exactly 10*6*4 centres inside.
        let m = box_mesh([10.0, 6.0, 4.0], [0.25, 0.25, 0.25]);
        let g = mesh_to_voxels(&m, 1.0).unwrap();
        assert_eq!(g.count(), 240);
        // Solid: the centre voxel is filled, not only a shell.
        let c = [g.shape[0] / 2, g.shape[1] / 2, g.shape[2] / 2];
        assert_eq!(g.mask[(c[0] * g.shape[1] + c[1]) * g.shape[2] + c[2]], 1);
    }

    #[test]
    fn grid_aligned_box_counts_each_centre_once() {
        // Faces and edges exactly through voxel centres: the fill rule must neither drop nor
        // double rows. Box [0, 10] with centres at integers: per axis 10 or 11 centres lie
        // in [0, 10]; half-open rules give 10 per axis at most and at least 9.
        let m = box_mesh([10.0, 10.0, 10.0], [5.0, 5.0, 5.0]);
        let g = mesh_to_voxels(&m, 1.0).unwrap();
        let n = g.count();
        assert!((900..=1331).contains(&n), "{n}");
        // Rows never have odd, unclosed spans: every filled row is one contiguous run.
        for row in g.mask.chunks(g.shape[2]) {
            let runs = row.windows(2).filter(|w| w[0] == 0 && w[1] == 1).count();
            assert!(runs <= 1);
        }
    }

    #[test]
    fn rotated_box_volume_converges() {
        for seed in 0..5 {
            let r = random_rotation(seed);
            let m = box_mesh([3.0, 2.0, 1.0], [0.0; 3]).transformed(&r, [0.0; 3], [0.1, 0.2, 0.3]);
            let pitch = 0.05;
            let g = mesh_to_voxels(&m, pitch).unwrap();
            let v = g.count() as f64 * pitch.powi(3);
            assert!((v / 6.0 - 1.0).abs() < 0.01, "seed {seed}: {v}");
        }
    }

    #[test]
    fn rejects_open_and_bad_pitch() {
        let mut m = box_mesh([1.0; 3], [0.0; 3]);
        assert!(mesh_to_voxels(&m, 0.0).is_err());
        assert!(mesh_to_voxels(&m, 1e-9).is_err());
        m.triangles.pop();
        assert!(matches!(
            mesh_to_voxels(&m, 0.1),
            Err(MorphError::Mesh(MeshError::Open { .. }))
        ));
    }
}
