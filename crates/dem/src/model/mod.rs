//! The block model: blocks, bonds, platens, parameters, and its construction from a grain.

pub mod block;
pub mod bond;
pub mod merge;
pub mod params;

use crate::contact::broad::sweep_and_prune;
use crate::contact::narrow::sat_separation;
use crate::error::DemError;
use crate::fragments::UnionFind;
use crate::geometry::cut::{cut_cells, CutReport, Piece};
use crate::geometry::gap::touch;
use crate::geometry::inside::InsideTester;
use crate::geometry::polyhedron::{intersect_coplanar, polygon_area_vector, FaceTag};
use crate::geometry::pose::{solid_mass_props, validate_mesh};
use crate::geometry::seeds::generate_seeds;
use crate::geometry::voronoi::voronoi_cells;
use block::Block;
use bond::{make_bond, make_gap_bond, Bond};
use glam::DVec3;
use grainbreak_morph::TriMesh;
use params::BondSection;
use params::Params;
use serde::Serialize;
use std::collections::{BTreeMap, HashSet};

/// Consistency figures of a block model (reported with every run).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ModelReport {
    /// Volume of the grain mesh (m³).
    pub grain_volume_m3: f64,
    /// Summed volume of the blocks (m³).
    pub block_volume_m3: f64,
    /// (block volume - grain volume) / grain volume.
    pub volume_error_rel: f64,
    /// Voronoi cells generated.
    pub n_cells: usize,
    /// Blocks after the cut.
    pub n_blocks: usize,
    /// Bonds, rigid links included.
    pub n_bonds: usize,
    /// Bonds that are rigid links inside a rigid body of glued blocks (`model::merge`).
    pub n_rigid_links: usize,
    /// With `Params::bond_gap_ratio`: bonds on shared faces below `min_bond_area_ratio`, and
    /// bonds on edge or vertex contacts (`bond::make_gap_bond`), among `n_bonds`. Left out of
    /// the JSON when zero (always without the option).
    #[serde(skip_serializing_if = "is_zero")]
    pub n_small_face_bonds: usize,
    /// Bonds on edge or vertex contacts (see `n_small_face_bonds`).
    #[serde(skip_serializing_if = "is_zero")]
    pub n_edge_vertex_bonds: usize,
    /// Blocks glued to a neighbour, and the number of rigid bodies that move independently.
    pub glued_blocks: usize,
    /// Rigid bodies that move independently.
    pub n_bodies: usize,
    /// What the cut of the Voronoi cells to the grain did.
    pub cut: CutReport,
    /// Blocks dropped because no bond tied them to the main body, and their volume.
    pub disconnected_blocks: usize,
    /// Volume of the dropped blocks (m³).
    pub disconnected_volume_m3: f64,
    /// Fraction of the bisector/split face area of the blocks not covered by a bond (zero
    /// inside the grain; non-zero only where a neighbour was cut away by the surface).
    pub unmatched_face_area_ratio: f64,
    /// Largest relative area difference between the two faces of a bond, among blocks that are
    /// whole Voronoi cells on both sides (must be ~1e-12: shared faces match).
    pub max_interior_face_mismatch: f64,
    /// Mean number of faces of blocks that were not cut by the surface.
    pub mean_faces_interior: f64,
    /// Smallest block volume (m³).
    pub min_block_volume_m3: f64,
    /// Largest block volume (m³).
    pub max_block_volume_m3: f64,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Which rule made a bond (`bonds_on_shared_faces`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum BondKind {
    Face,
    SmallFace,
    EdgeVertex,
}

/// The assembly of blocks and bonds ready to be crushed (blocks in the posed frame).
#[derive(Clone, Debug)]
pub struct BlockModel {
    /// The blocks, in the posed frame.
    pub blocks: Vec<Block>,
    /// The bonds between them.
    pub bonds: Vec<Bond>,
    /// Consistency figures.
    pub report: ModelReport,
}

/// Axis-aligned bounds of a mesh.
pub fn mesh_bounds(mesh: &TriMesh) -> (DVec3, DVec3) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for v in &mesh.vertices {
        lo = lo.min(DVec3::from(*v));
        hi = hi.max(DVec3::from(*v));
    }
    (lo, hi)
}

/// Build the bonded-block model of a (posed) grain: seeds, Voronoi cells, surface cut, blocks
/// with exact mass properties, bonds on shared faces; then enforce the checks (volume sum
/// within 2 % of the grain volume, shared faces match).
pub fn build_block_model(mesh: &TriMesh, p: &Params) -> Result<BlockModel, DemError> {
    p.validate()?;
    validate_mesh(mesh)?;
    let grain = solid_mass_props(mesh);
    let (lo, hi) = mesh_bounds(mesh);
    let tester = InsideTester::new(mesh);
    let seeds = generate_seeds(
        &tester,
        lo,
        hi,
        grain.volume_m3,
        p.n_blocks,
        p.lloyd_iterations,
        p.seed,
    )?;
    let pad = 0.05 * (hi - lo);
    let cells = voronoi_cells(&seeds, lo - pad, hi + pad);
    let (pieces, cut_rep) = cut_cells(&cells, &tester, &p.cut, grain.volume_m3);
    if pieces.len() < 2 {
        return Err(DemError::Model(format!(
            "only {} block(s) after the surface cut",
            pieces.len()
        )));
    }
    let mut blocks: Vec<Block> = pieces
        .iter()
        .map(|pc| Block::from_world(&pc.poly, p.density_kg_m3, pc.cell))
        .collect();
    let (mut bonds, mut kinds, match_stats) = bonds_on_shared_faces(&pieces, &blocks, p);

    // Keep the largest bond-connected set of blocks; any other is loose material (a piece cut
    // off by a thin surface feature) that cannot take part in the test.
    let mut uf = UnionFind::new(blocks.len());
    for b in &bonds {
        uf.union(b.a as usize, b.b as usize);
    }
    let mut comp_vol: BTreeMap<usize, f64> = BTreeMap::new();
    for (i, b) in blocks.iter().enumerate() {
        *comp_vol.entry(uf.find(i)).or_insert(0.0) += b.volume_m3;
    }
    let main = comp_vol
        .iter()
        .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(a.0)))
        .map(|(k, _)| *k)
        .unwrap();
    let keep: Vec<bool> = (0..blocks.len()).map(|i| uf.find(i) == main).collect();
    let mut remap = vec![u32::MAX; blocks.len()];
    let mut nb = Vec::new();
    let mut dropped = 0usize;
    let mut dropped_vol = 0.0;
    for (i, b) in blocks.into_iter().enumerate() {
        if keep[i] {
            remap[i] = nb.len() as u32;
            nb.push(b);
        } else {
            dropped += 1;
            dropped_vol += b.volume_m3;
        }
    }
    blocks = nb;
    let kept: Vec<bool> = bonds.iter().map(|b| keep[b.a as usize]).collect();
    let mut k = kept.iter();
    bonds.retain(|_| *k.next().unwrap());
    let mut k = kept.iter();
    kinds.retain(|_| *k.next().unwrap());
    for b in &mut bonds {
        b.a = remap[b.a as usize];
        b.b = remap[b.b as usize];
    }
    let glued = merge::merge_small_blocks(
        &blocks,
        &mut bonds,
        p.cut.merge_volume_ratio,
        grain.volume_m3 / cells.len().max(1) as f64,
    );
    let n_rigid = bonds.iter().filter(|b| b.rigid).count();

    let block_volume: f64 = blocks.iter().map(|b| b.volume_m3).sum();
    let rel = (block_volume - grain.volume_m3) / grain.volume_m3;
    let interior: Vec<&Piece> = pieces
        .iter()
        .zip(&keep)
        .filter(|(pc, k)| **k && pc.poly.faces.iter().all(|f| f.tag != FaceTag::Surface))
        .map(|(pc, _)| pc)
        .collect();
    let report = ModelReport {
        grain_volume_m3: grain.volume_m3,
        block_volume_m3: block_volume,
        volume_error_rel: rel,
        n_cells: cells.len(),
        n_blocks: blocks.len(),
        n_bonds: bonds.len(),
        n_rigid_links: n_rigid,
        n_small_face_bonds: kinds.iter().filter(|&&k| k == BondKind::SmallFace).count(),
        n_edge_vertex_bonds: kinds.iter().filter(|&&k| k == BondKind::EdgeVertex).count(),
        glued_blocks: glued,
        n_bodies: blocks.len() - glued,
        cut: cut_rep,
        disconnected_blocks: dropped,
        disconnected_volume_m3: dropped_vol,
        unmatched_face_area_ratio: match_stats.0,
        max_interior_face_mismatch: match_stats.1,
        mean_faces_interior: if interior.is_empty() {
            0.0
        } else {
            interior.iter().map(|pc| pc.poly.faces.len()).sum::<usize>() as f64
                / interior.len() as f64
        },
        min_block_volume_m3: blocks
            .iter()
            .map(|b| b.volume_m3)
            .fold(f64::INFINITY, f64::min),
        max_block_volume_m3: blocks.iter().map(|b| b.volume_m3).fold(0.0, f64::max),
    };
    if rel.abs() > 0.02 {
        return Err(DemError::Model(format!(
            "block volume {:.4e} m^3 differs from the grain volume {:.4e} m^3 by {:.2} % (> 2 %); \
             cut report: {:?}",
            block_volume,
            grain.volume_m3,
            100.0 * rel,
            report.cut
        )));
    }
    if report.max_interior_face_mismatch > 1e-6 {
        return Err(DemError::Model(format!(
            "shared faces do not match: relative area mismatch {:.3e}",
            report.max_interior_face_mismatch
        )));
    }
    Ok(BlockModel {
        blocks,
        bonds,
        report,
    })
}

/// Blocks and bonds from given convex pieces, without the grain checks: for hand-built
/// assemblies (tests, analytic benchmarks). Faces to be bonded must carry the same
/// `Bisector`/`Split` tag on both sides with opposite normals.
pub fn assemble(pieces: &[Piece], p: &Params) -> BlockModel {
    let blocks: Vec<Block> = pieces
        .iter()
        .map(|pc| Block::from_world(&pc.poly, p.density_kg_m3, pc.cell))
        .collect();
    let (bonds, kinds, stats) = bonds_on_shared_faces(pieces, &blocks, p);
    let v: f64 = blocks.iter().map(|b| b.volume_m3).sum();
    let report = ModelReport {
        grain_volume_m3: v,
        block_volume_m3: v,
        n_cells: pieces.len(),
        n_blocks: blocks.len(),
        n_bonds: bonds.len(),
        n_small_face_bonds: kinds.iter().filter(|&&k| k == BondKind::SmallFace).count(),
        n_edge_vertex_bonds: kinds.iter().filter(|&&k| k == BondKind::EdgeVertex).count(),
        n_bodies: blocks.len(),
        unmatched_face_area_ratio: stats.0,
        max_interior_face_mismatch: stats.1,
        ..Default::default()
    };
    BlockModel {
        blocks,
        bonds,
        report,
    }
}

/// Bonds between blocks whose faces lie on the same bisector or split plane with opposite
/// normals; the bond face is the intersection of the two face polygons. With
/// `Params::bond_gap_ratio` also the faces below `min_bond_area_ratio` and every other pair of
/// blocks within the gap tolerance (edge and vertex contacts, after the face bonds, in pair
/// order). Returns the bonds, what made each, and (unmatched face area ratio, max interior
/// face mismatch).
fn bonds_on_shared_faces(
    pieces: &[Piece],
    blocks: &[Block],
    p: &Params,
) -> (Vec<Bond>, Vec<BondKind>, (f64, f64)) {
    // plane tag -> (piece, face index); BTreeMap keeps the bond order deterministic.
    let mut by_tag: BTreeMap<FaceTag, Vec<(usize, usize)>> = BTreeMap::new();
    let mut internal_area = 0.0;
    for (i, pc) in pieces.iter().enumerate() {
        for (k, f) in pc.poly.faces.iter().enumerate() {
            if matches!(f.tag, FaceTag::Bisector { .. } | FaceTag::Split(_)) {
                by_tag.entry(f.tag).or_default().push((i, k));
                internal_area += polygon_area_vector(&f.verts).length();
            }
        }
    }
    // (block a, block b, shared polygon, area, face area mismatch, (face of a, face of b)).
    type Candidate = (usize, usize, Vec<DVec3>, f64, f64, (u32, u32));
    let mut cands: Vec<Candidate> = Vec::new();
    for list in by_tag.values() {
        for (x, &(i, fi)) in list.iter().enumerate() {
            for &(j, fj) in &list[x + 1..] {
                if i == j {
                    continue;
                }
                let (fa, fb) = (&pieces[i].poly.faces[fi], &pieces[j].poly.faces[fj]);
                if fa.normal.dot(fb.normal) > -0.999_999 {
                    continue;
                }
                let (a, b, fa, fb, fids) = if i < j {
                    (i, j, fa, fb, (fi as u32, fj as u32))
                } else {
                    (j, i, fb, fa, (fj as u32, fi as u32))
                };
                let tol = 1e-10 * pieces[a].poly.extent();
                let mut rev: Vec<DVec3> = fb.verts.clone();
                rev.reverse();
                let inter = intersect_coplanar(&fa.verts, &rev, fa.normal, tol);
                if inter.len() < 3 {
                    continue;
                }
                let area = polygon_area_vector(&inter).length();
                let a_fa = polygon_area_vector(&fa.verts).length();
                let a_fb = polygon_area_vector(&fb.verts).length();
                cands.push((
                    a,
                    b,
                    inter,
                    area,
                    (a_fa - a_fb).abs() / a_fa.max(a_fb),
                    fids,
                ));
            }
        }
    }
    let mean_area = cands.iter().map(|c| c.3).sum::<f64>() / cands.len().max(1) as f64;
    let mut bonds = Vec::with_capacity(cands.len());
    let mut kinds = Vec::with_capacity(cands.len());
    let mut bonded_area = 0.0;
    let mut max_mismatch: f64 = 0.0;
    // Whole Voronoi cells on both sides must have identical faces; cut or split cells need not.
    let surface_touched = |i: usize| {
        pieces[i]
            .poly
            .faces
            .iter()
            .any(|f| matches!(f.tag, FaceTag::Surface | FaceTag::Split(_)))
    };
    for (a, b, poly, area, mism, fids) in cands {
        let small = area < p.min_bond_area_ratio * mean_area;
        if small && p.bond_gap_ratio.is_none() {
            continue;
        }
        if let Some(bd) = make_bond(a as u32, b as u32, fids, &blocks[a], &blocks[b], &poly, p) {
            bonded_area += 2.0 * area;
            if !surface_touched(a) && !surface_touched(b) {
                max_mismatch = max_mismatch.max(mism);
            }
            bonds.push(bd);
            kinds.push(if small {
                BondKind::SmallFace
            } else {
                BondKind::Face
            });
        }
    }
    // Edge and vertex contacts: only the `pfc` section bonds them (the others' section is the
    // shared area, zero here; `make_gap_bond`).
    if let (Some(g), BondSection::Pfc) = (p.bond_gap_ratio, p.bond_section) {
        let r_mean = blocks.iter().map(|b| b.r_eq_m).sum::<f64>() / blocks.len().max(1) as f64;
        let tol = (g + 1e-9) * r_mean;
        let bonded: HashSet<(u32, u32)> = bonds.iter().map(|b| (b.a, b.b)).collect();
        let (lo, hi): (Vec<DVec3>, Vec<DVec3>) = pieces.iter().map(|pc| pc.poly.aabb()).unzip();
        for (i, j) in sweep_and_prune(&lo, &hi, 2.0 * tol) {
            if bonded.contains(&(i, j)) {
                continue;
            }
            let (pa, pb) = (&pieces[i as usize].poly, &pieces[j as usize].poly);
            if sat_separation(pa, pb) > tol {
                continue;
            }
            let Some(t) = touch(pa, pb, tol) else {
                continue;
            };
            let (ba, bb) = (&blocks[i as usize], &blocks[j as usize]);
            if let Some(bd) = make_gap_bond(i, j, ba, bb, t.midpoint(), &t.points, p) {
                bonds.push(bd);
                kinds.push(BondKind::EdgeVertex);
            }
        }
    }
    let unmatched = if internal_area > 0.0 {
        1.0 - bonded_area / internal_area
    } else {
        0.0
    };
    (bonds, kinds, (unmatched, max_mismatch))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::polyhedron::ConvexPolyhedron;
    use crate::geometry::pose::tests::box_mesh;
    use glam::DMat3;

    #[test]
    fn box_grain_model_checks() {
        let m = box_mesh(
            DVec3::new(1e-3, 0.7e-3, 0.5e-3),
            DMat3::IDENTITY,
            DVec3::ZERO,
        );
        let p = Params {
            n_blocks: 40,
            ..Params::default()
        };
        let bm = build_block_model(&m, &p).unwrap();
        let r = &bm.report;
        assert!(r.volume_error_rel.abs() < 0.02, "{r:?}");
        assert!(r.max_interior_face_mismatch < 1e-9, "{r:?}");
        // Inside a convex grain every internal face is bonded in full.
        assert!(r.unmatched_face_area_ratio.abs() < 1e-4, "{r:?}");
        assert!(
            bm.bonds.len() > 3 * bm.blocks.len(),
            "{} bonds",
            bm.bonds.len()
        );
        // Mass: sum of block masses = rho V.
        let m_sum: f64 = bm.blocks.iter().map(|b| b.mass_kg).sum();
        assert!((m_sum - 2650.0 * r.block_volume_m3).abs() < 1e-9 * m_sum);
        // Bond normal points from a to b.
        for b in &bm.bonds {
            let d = bm.blocks[b.b as usize].x0_m - bm.blocks[b.a as usize].x0_m;
            assert!(d.dot(b.normal0) > 0.0);
        }
        // Deterministic.
        let bm2 = build_block_model(&m, &p).unwrap();
        assert_eq!(bm2.bonds.len(), bm.bonds.len());
        assert_eq!(bm2.blocks[7].x0_m, bm.blocks[7].x0_m);
    }

    /// A box whose faces are `Surface` except those with the given outward normals.
    fn tagged_box(lo: DVec3, hi: DVec3, cell: u32, tags: &[(DVec3, FaceTag)]) -> Piece {
        let mut poly = ConvexPolyhedron::from_box(lo, hi, FaceTag::Surface);
        for f in &mut poly.faces {
            if let Some((_, t)) = tags.iter().find(|(n, _)| f.normal.dot(*n) > 0.999) {
                f.tag = *t;
            }
        }
        Piece { poly, cell }
    }

    /// Unit cubes A = [0,1]^3 and B = A + x (sharing the face x = 1, area 1) and a cube F at
    /// x, y in [1, 2], z in [z0, z0 + 1], whose face y = 1 overlaps B's over z in [z0, 1]
    /// (area 1 - z0) and which touches A only along the edge x = y = 1, z in [z0, 1]; F is
    /// moved by `dx` along x (a gap of dx to A).
    fn three_cubes(z0: f64, dx: f64) -> Vec<Piece> {
        let ab = FaceTag::Bisector { lo: 0, hi: 1 };
        let bf = FaceTag::Bisector { lo: 1, hi: 2 };
        vec![
            tagged_box(DVec3::ZERO, DVec3::ONE, 0, &[(DVec3::X, ab)]),
            tagged_box(
                DVec3::X,
                DVec3::new(2.0, 1.0, 1.0),
                1,
                &[(-DVec3::X, ab), (DVec3::Y, bf)],
            ),
            tagged_box(
                DVec3::new(1.0 + dx, 1.0, z0),
                DVec3::new(2.0 + dx, 2.0, z0 + 1.0),
                2,
                &[(-DVec3::Y, bf)],
            ),
        ]
    }

    #[test]
    fn bond_gap_ratio_bonds_small_faces_and_edge_contacts() {
        let params = |section, gap| Params {
            bond_section: section,
            bond_gap_ratio: gap,
            // Faces below half the mean bond area (here B-F, 0.1 against 0.55) are "small".
            min_bond_area_ratio: 0.5,
            bond_radius_multiplier: 0.75,
            ..Params::default()
        };
        let pairs = |m: &BlockModel| -> Vec<(u32, u32)> {
            let mut v: Vec<_> = m.bonds.iter().map(|b| (b.a, b.b)).collect();
            v.sort();
            v
        };
        let pieces = three_cubes(0.9, 0.0);
        // Without the option: the one large face only, whatever the section.
        for sec in [BondSection::Face, BondSection::Pfc, BondSection::PfcArea] {
            let m = assemble(&pieces, &params(sec, None));
            assert_eq!(pairs(&m), vec![(0, 1)], "{sec:?}");
            assert_eq!(
                m.report.n_small_face_bonds + m.report.n_edge_vertex_bonds,
                0
            );
        }
        // pfc with the option: also the small face B-F and the edge contact A-F.
        let p = params(BondSection::Pfc, Some(0.0));
        let m = assemble(&pieces, &p);
        assert_eq!(pairs(&m), vec![(0, 1), (0, 2), (1, 2)]);
        assert_eq!(m.report.n_small_face_bonds, 1);
        assert_eq!(m.report.n_edge_vertex_bonds, 1);
        let e = m.bonds.iter().find(|b| (b.a, b.b) == (0, 2)).unwrap();
        // Normal: centroid to centroid, (0.5, 0.5, 0.5) -> (1.5, 1.5, 1.4); point: the middle
        // of the touching segment x = y = 1, z in [0.9, 1].
        let n = DVec3::new(1.0, 1.0, 0.9).normalize();
        assert!((e.normal0 - n).length() < 1e-12, "{:?}", e.normal0);
        assert!((e.centroid0_m - DVec3::new(1.0, 1.0, 0.95)).length() < 1e-12);
        assert_eq!(
            (e.face_a, e.face_b, e.face_area_m2),
            (u32::MAX, u32::MAX, 0.0)
        );
        // The PFC disc: R_bar = pb_rmul min(R1, R2) = 0.75 sqrt(3) / 2, length R1 + R2.
        let r = 3f64.sqrt() / 2.0;
        let rb = 0.75 * r;
        assert!((e.section.area_m2 - std::f64::consts::PI * rb * rb).abs() < 1e-12);
        assert!((e.length_m - 2.0 * r).abs() < 1e-12);
        // The frame is glued to both blocks: the bond point relative to each centroid.
        let ra = DMat3::from_quat(m.blocks[0].q0);
        assert!((ra * e.p_a - (e.centroid0_m - m.blocks[0].x0_m)).length() < 1e-12);
        assert!((ra * e.n_a - n).length() < 1e-12);
        // face and pfc-area: the small face is bonded, the edge (no shared area) is not.
        for sec in [BondSection::Face, BondSection::PfcArea] {
            let m = assemble(&pieces, &params(sec, Some(0.0)));
            assert_eq!(pairs(&m), vec![(0, 1), (1, 2)], "{sec:?}");
            assert_eq!(m.report.n_small_face_bonds, 1);
            assert_eq!(m.report.n_edge_vertex_bonds, 0);
        }
        // F moved 0.01 away from A: not touching; within a gap of 0.02 r_eq (r_eq of a unit
        // cube 0.62, so 0.0124) it is bonded again, at the middle of the gap.
        let pieces = three_cubes(0.0, 0.01);
        let m = assemble(&pieces, &params(BondSection::Pfc, Some(0.0)));
        assert_eq!(pairs(&m), vec![(0, 1), (1, 2)]);
        let m = assemble(&pieces, &params(BondSection::Pfc, Some(0.02)));
        assert_eq!(pairs(&m), vec![(0, 1), (0, 2), (1, 2)]);
        let e = m.bonds.iter().find(|b| (b.a, b.b) == (0, 2)).unwrap();
        assert!((e.centroid0_m - DVec3::new(1.005, 1.0, 0.5)).length() < 1e-12);
        // A pair that shares a face is not bonded twice.
        let m = assemble(&three_cubes(0.0, 0.0), &params(BondSection::Pfc, Some(0.0)));
        assert_eq!(pairs(&m), vec![(0, 1), (0, 2), (1, 2)]);
        assert_eq!(m.report.n_edge_vertex_bonds, 1);
    }
}
