//! Fragments: connected components of the graph of intact bonds (PFC's definition), with their
//! volume, centroid, size and surface, so that morphology can measure them.

use crate::fragment_surface::fragment_surface;
use crate::geometry::pose::{d_eq, principal_rotation};
use crate::model::block::Block;
use glam::{DMat3, DQuat, DVec3};
use grainbreak_morph::TriMesh;
use serde::Serialize;

pub use grainbreak_volume::union_find::{components, UnionFind};

/// A block whose fraction of broken bonds reaches this lies on a fracture surface (a block on
/// a planar crack loses the bonds crossing it, about a third of its ~14 faces).
pub const LOOSE_DAMAGE_FRACTION: f64 = 0.2;

/// Edges of the "loose" fragment graph: the intact bonds minus those that are both unloaded
/// and damaged. `bonds[k] = (a, b)`; `intact`, `loaded` (the bond carries at least
/// `loose_bond_ratio` of its strength) and `rigid` per bond; `n` blocks.
///
/// Why both conditions: after the splitting failure a few intact bonds may still join the two
/// halves (dem.md: seen with YADE's bonded spheres), so the strict bond-graph count says 1.
/// Such bridges carry no load once the halves are apart, but neither does any bond inside a
/// fragment that has come to rest, so removing every unloaded bond dissolved relaxed
/// fragments into single blocks. A bridge lies on the fracture surface: both its blocks have
/// lost many of their bonds (broken fraction of each >= [`LOOSE_DAMAGE_FRACTION`]), while
/// the bonds that tie a fragment's surface layer to its inside have an undamaged block.
/// Rigid links are kept. A fragment one block thick may fall apart under this rule.
pub fn loose_edges(
    n: usize,
    bonds: &[(usize, usize)],
    intact: &[bool],
    loaded: &[bool],
    rigid: &[bool],
) -> Vec<(usize, usize)> {
    let mut total = vec![0usize; n];
    let mut broken = vec![0usize; n];
    for (k, &(a, b)) in bonds.iter().enumerate() {
        if rigid[k] {
            continue;
        }
        for i in [a, b] {
            total[i] += 1;
            broken[i] += (!intact[k]) as usize;
        }
    }
    let frac = |i: usize| {
        if total[i] == 0 {
            0.0
        } else {
            broken[i] as f64 / total[i] as f64
        }
    };
    bonds
        .iter()
        .enumerate()
        .filter(|&(k, &(a, b))| {
            intact[k] && (rigid[k] || loaded[k] || frac(a).min(frac(b)) < LOOSE_DAMAGE_FRACTION)
        })
        .map(|(_, &e)| e)
        .collect()
}

/// One fragment.
#[derive(Clone, Debug, Serialize)]
pub struct Fragment {
    /// Index of the fragment, by decreasing volume.
    pub id: usize,
    /// Blocks it is made of.
    pub blocks: Vec<usize>,
    /// Volume (m³).
    pub volume_m3: f64,
    /// Volume-equivalent diameter (m).
    pub d_eq_m: f64,
    /// Centroid in the current poses (m).
    pub centroid_m: [f64; 3],
    /// Extents along the fragment's principal axes, a >= b >= c (m).
    pub a_m: f64,
    /// Intermediate extent (m).
    pub b_m: f64,
    /// Smallest extent (m).
    pub c_m: f64,
    /// Area of the fragment's surface (the boundary of the union of its blocks, m^2).
    pub area_m2: f64,
    /// Wadell sphericity (36 pi V^2)^(1/3) / A from `volume_m3` and `area_m2`.
    pub si: f64,
    /// A primary fragment: at least `primary_ratio` of the grain's volume.
    pub primary: bool,
    /// The closed, oriented surface in the current poses
    /// ([`crate::fragment_surface::fragment_surface`]).
    #[serde(skip)]
    pub surface: TriMesh,
}

/// Fragments from the intact bonds `edges` (pairs of block indices) and the current poses.
/// Fragments are sorted by decreasing volume (ties by smallest block index) and numbered.
pub fn fragments(
    blocks: &[Block],
    pos: &[DVec3],
    rot: &[DQuat],
    edges: &[(usize, usize)],
    grain_volume_m3: f64,
    primary_ratio: f64,
) -> (Vec<Fragment>, Vec<usize>) {
    let label = components(blocks.len(), edges.iter().copied());
    let n = label.iter().copied().max().map_or(0, |m| m + 1);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, &l) in label.iter().enumerate() {
        members[l].push(i);
    }
    let mut frags: Vec<Fragment> = members
        .into_iter()
        .map(|m| {
            let vol: f64 = m.iter().map(|&i| blocks[i].volume_m3).sum();
            let c: DVec3 = m
                .iter()
                .map(|&i| pos[i] * blocks[i].volume_m3)
                .sum::<DVec3>()
                / vol;
            // Covariance: each block's own (from its inertia) plus the parallel-axis term.
            let mut cov = DMat3::ZERO;
            for &i in &m {
                let b = &blocks[i];
                let rho = b.mass_kg / b.volume_m3;
                let tr_c =
                    (b.inertia_kg_m2.x + b.inertia_kg_m2.y + b.inertia_kg_m2.z) / (2.0 * rho);
                let cb = DMat3::from_diagonal(DVec3::splat(tr_c) - b.inertia_kg_m2 / rho);
                let r = DMat3::from_quat(rot[i]);
                let d = pos[i] - c;
                cov += r * cb * r.transpose()
                    + DMat3::from_cols(d * d.x, d * d.y, d * d.z) * b.volume_m3;
            }
            let (axes, _) = principal_rotation(cov);
            let mut lo = DVec3::splat(f64::INFINITY);
            let mut hi = DVec3::splat(f64::NEG_INFINITY);
            for &i in &m {
                let r = DMat3::from_quat(rot[i]);
                for v in &blocks[i].verts {
                    let p = axes * (r * *v + pos[i] - c);
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
            // Sorted: the variance order of the axes need not be the order of the extents.
            let mut e = (hi - lo).to_array();
            e.sort_by(|x, y| y.total_cmp(x));
            let surface = fragment_surface(blocks, pos, rot, &m);
            let area = surface.area();
            Fragment {
                id: 0,
                blocks: m,
                volume_m3: vol,
                d_eq_m: d_eq(vol),
                centroid_m: c.to_array(),
                a_m: e[0],
                b_m: e[1],
                c_m: e[2],
                area_m2: area,
                si: (36.0 * std::f64::consts::PI * vol * vol).cbrt() / area,
                primary: vol >= primary_ratio * grain_volume_m3,
                surface,
            }
        })
        .collect();
    frags.sort_by(|a, b| {
        b.volume_m3
            .total_cmp(&a.volume_m3)
            .then(a.blocks[0].cmp(&b.blocks[0]))
    });
    let mut block_frag = vec![0usize; blocks.len()];
    for (k, f) in frags.iter_mut().enumerate() {
        f.id = k;
        for &i in &f.blocks {
            block_frag[i] = k;
        }
    }
    (frags, block_frag)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two 3 x 3 x 2 slabs of blocks on a lattice (slab A: z = 0, 1; slab B: z = 2, 3), bonds
    /// between lattice neighbours inside a slab, and across the gap z = 1 | 2 from each block
    /// to the five blocks facing it (itself and its in-plane neighbours), as between Voronoi
    /// cells. Every bond across the gap is broken except the centre-to-centre one (a bridge).
    /// Returns the bonds, their intact flags and the bridge's index.
    fn two_slabs() -> (Vec<(usize, usize)>, Vec<bool>, usize) {
        let id = |x: usize, y: usize, z: usize| 9 * z + 3 * y + x;
        let mut bonds = Vec::new();
        let mut intact = Vec::new();
        let mut bridge = 0;
        for z in 0..4 {
            for y in 0..3 {
                for x in 0..3 {
                    if x < 2 {
                        bonds.push((id(x, y, z), id(x + 1, y, z)));
                        intact.push(true);
                    }
                    if y < 2 {
                        bonds.push((id(x, y, z), id(x, y + 1, z)));
                        intact.push(true);
                    }
                    if z == 0 || z == 2 {
                        bonds.push((id(x, y, z), id(x, y, z + 1)));
                        intact.push(true);
                    }
                }
            }
        }
        for y in 0..3i32 {
            for x in 0..3i32 {
                for (dx, dy) in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let (u, v) = (x + dx, y + dy);
                    if (0..3).contains(&u) && (0..3).contains(&v) {
                        let is_bridge = (x, y, u, v) == (1, 1, 1, 1);
                        if is_bridge {
                            bridge = bonds.len();
                        }
                        bonds.push((id(x as usize, y as usize, 1), id(u as usize, v as usize, 2)));
                        intact.push(is_bridge);
                    }
                }
            }
        }
        (bonds, intact, bridge)
    }

    #[test]
    fn loose_fragments_split_at_unloaded_bridges_and_keep_relaxed_fragments() {
        let (bonds, intact, bridge) = two_slabs();
        let m = bonds.len();
        let no = vec![false; m];
        let strict: Vec<(usize, usize)> = bonds
            .iter()
            .zip(&intact)
            .filter(|(_, &i)| i)
            .map(|(e, _)| *e)
            .collect();
        // The bridge keeps the strict bond graph in one piece.
        assert!(components(36, strict.iter().copied())
            .iter()
            .all(|&x| x == 0));
        // Everything at rest (no bond loaded): the bridge joins two blocks that lost 4 of
        // their 10 bonds and is dropped; bonds to the undamaged outer layers are kept, so each
        // slab stays whole: exactly two fragments of 18 blocks.
        let e = loose_edges(36, &bonds, &intact, &no, &no);
        let l = components(36, e.iter().copied());
        assert!(l[..18].iter().all(|&x| x == l[0]), "{l:?}");
        assert!(l[18..].iter().all(|&x| x == l[18]), "{l:?}");
        assert_ne!(l[0], l[18]);
        // A loaded bridge still holds the slabs together, and so does a rigid link.
        let mut loaded = no.clone();
        loaded[bridge] = true;
        let e = loose_edges(36, &bonds, &intact, &loaded, &no);
        assert!(components(36, e.iter().copied()).iter().all(|&x| x == 0));
        let e = loose_edges(36, &bonds, &intact, &no, &loaded);
        assert!(components(36, e.iter().copied()).iter().all(|&x| x == 0));
        // An intact grain at rest (no bond broken, none loaded) is one fragment, not 36: the
        // rule of the last session (drop every unloaded bond) made every block a fragment.
        let all = vec![true; m];
        let e = loose_edges(36, &bonds, &all, &no, &no);
        assert!(components(36, e.iter().copied()).iter().all(|&x| x == 0));
    }
}
