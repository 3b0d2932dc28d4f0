//! Fragments: connected components of the graph of intact bonds (PFC's definition), with their
//! volume, centroid, size and surface, so that morphology can measure them.

use crate::geometry::polyhedron::polygon_area_vector;
use crate::geometry::pose::{d_eq, principal_rotation};
use crate::model::block::Block;
use glam::{DMat3, DQuat, DVec3};
use grainbreak_morph::TriMesh;
use serde::Serialize;

/// Disjoint-set forest with path halving and union by size.
#[derive(Clone, Debug)]
pub struct UnionFind {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl UnionFind {
    pub fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }
    pub fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }
    pub fn union(&mut self, a: usize, b: usize) {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        if self.size[ra] < self.size[rb] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb] = ra;
        self.size[ra] += self.size[rb];
    }
}

/// Component label of each node (labels 0.. in order of the smallest node of each component),
/// given the edges.
pub fn components(n: usize, edges: impl IntoIterator<Item = (usize, usize)>) -> Vec<usize> {
    let mut uf = UnionFind::new(n);
    for (a, b) in edges {
        uf.union(a, b);
    }
    let mut label = vec![usize::MAX; n];
    let mut root_label = vec![usize::MAX; n];
    let mut next = 0;
    for i in 0..n {
        let r = uf.find(i);
        if root_label[r] == usize::MAX {
            root_label[r] = next;
            next += 1;
        }
        label[i] = root_label[r];
    }
    label
}

/// One fragment.
#[derive(Clone, Debug, Serialize)]
pub struct Fragment {
    pub id: usize,
    pub blocks: Vec<usize>,
    pub volume_m3: f64,
    pub d_eq_m: f64,
    pub centroid_m: [f64; 3],
    /// Extents along the fragment's principal axes, a >= b >= c (m).
    pub a_m: f64,
    pub b_m: f64,
    pub c_m: f64,
    pub primary: bool,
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
            let e = hi - lo;
            Fragment {
                id: 0,
                blocks: m,
                volume_m3: vol,
                d_eq_m: d_eq(vol),
                centroid_m: c.to_array(),
                a_m: e.x,
                b_m: e.y,
                c_m: e.z,
                primary: vol >= primary_ratio * grain_volume_m3,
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

/// Surface of a fragment as a triangle soup: every face of its blocks except faces fully
/// covered (area >= 99.9 %) by intact bonds to blocks of the same fragment. Faces shared only
/// in part are kept on both sides, so the surface double-counts those patches (small) but the
/// enclosed volume by the divergence theorem stays exact (matched internal faces cancel).
/// `covered[i][k]` is the bonded area on face k of block i inside the fragment.
pub fn fragment_mesh(
    blocks: &[Block],
    pos: &[DVec3],
    rot: &[DQuat],
    members: &[usize],
    covered: &[Vec<f64>],
) -> TriMesh {
    let mut v: Vec<[f64; 3]> = Vec::new();
    let mut t: Vec<[u32; 3]> = Vec::new();
    for &i in members {
        let r = DMat3::from_quat(rot[i]);
        for (k, f) in blocks[i].shape.faces.iter().enumerate() {
            let a = polygon_area_vector(&f.verts).length();
            if covered[i].get(k).copied().unwrap_or(0.0) >= 0.999 * a {
                continue;
            }
            let base = v.len() as u32;
            for p in &f.verts {
                v.push((r * *p + pos[i]).to_array());
            }
            for j in 1..f.verts.len() as u32 - 1 {
                t.push([base, base + j, base + j + 1]);
            }
        }
    }
    TriMesh::new(v, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn union_find_components_on_hand_built_graphs() {
        // 0-1-2, 3-4, 5 alone, 6-7-8-6 cycle.
        let l = components(9, [(0, 1), (1, 2), (3, 4), (6, 7), (7, 8), (8, 6)]);
        assert_eq!(l, vec![0, 0, 0, 1, 1, 2, 3, 3, 3]);
        // Chain given backwards still one component.
        let l = components(5, [(4, 3), (3, 2), (2, 1), (1, 0)]);
        assert!(l.iter().all(|&x| x == 0));
        // No edges: every node its own fragment.
        let l = components(4, []);
        assert_eq!(l, vec![0, 1, 2, 3]);
        // Self-loops and duplicate edges change nothing.
        let l = components(3, [(0, 0), (1, 2), (2, 1)]);
        assert_eq!(l, vec![0, 1, 1]);
    }
}
