//! Prediction on quantised features (one byte per feature and row).

use super::packed::LANES;
use super::RandomForest;

/// The forest on quantised features: every threshold of feature f is one of at most 255
/// distinct values (the training bin edges), so a row can be replaced by its bin indices
/// (`#edges < x`, one byte per feature) and `x <= edges[b]` by `bin <= b`, exactly. Rows
/// shrink from 4 to 1 byte per feature and nodes to 8 bytes, so a block of rows and the top
/// of a tree stay in L1: the same result as the float walk, several times faster.
pub(super) struct Binned {
    edges: Vec<Vec<f32>>,
    /// `edges` padded to 255 entries with +inf.
    padded: Vec<[f32; 255]>,
    pub(super) trees: Vec<BTree>,
}

#[derive(Clone, Copy)]
#[repr(C)]
pub(super) struct BNode {
    /// Left child; the right child is `left + 1` (how `fit` allocates them). A leaf points
    /// to itself with bin 255, which every row satisfies.
    left: u32,
    feature: u16,
    bin: u8,
    _pad: u8,
}

pub(super) struct BTree {
    nodes: Vec<BNode>,
    value: Vec<f32>,
}

impl Binned {
    /// `None` when the forest does not fit the byte layout (a model not made by `fit`).
    // `i` indexes the tree's four parallel arrays.
    #[allow(clippy::needless_range_loop)]
    pub(super) fn new(f: &RandomForest) -> Option<Self> {
        if f.n_features > u16::MAX as usize {
            return None;
        }
        let mut edges: Vec<Vec<f32>> = vec![Vec::new(); f.n_features];
        for t in &f.trees {
            for i in 0..t.feature.len() {
                if t.feature[i] >= 0 {
                    edges[t.feature[i] as usize].push(t.threshold[i]);
                }
            }
        }
        for e in edges.iter_mut() {
            e.sort_by(|a, b| a.total_cmp(b));
            e.dedup();
            if e.len() > 255 {
                return None;
            }
        }
        let mut trees = Vec::with_capacity(f.trees.len());
        for t in &f.trees {
            let n = t.feature.len();
            let mut nodes = Vec::with_capacity(n);
            let mut value = vec![0f32; n];
            for i in 0..n {
                if t.feature[i] < 0 {
                    nodes.push(BNode {
                        left: i as u32,
                        feature: 0,
                        bin: 255,
                        _pad: 0,
                    });
                    value[i] = t.threshold[i];
                } else {
                    if t.right[i] != t.left[i] + 1 {
                        return None;
                    }
                    let fe = t.feature[i] as usize;
                    let b = edges[fe].partition_point(|&e| e < t.threshold[i]);
                    nodes.push(BNode {
                        left: t.left[i],
                        feature: fe as u16,
                        bin: b as u8,
                        _pad: 0,
                    });
                }
            }
            trees.push(BTree { nodes, value });
        }
        let padded = edges
            .iter()
            .map(|e| {
                let mut p = [f32::INFINITY; 255];
                p[..e.len()].copy_from_slice(e);
                p
            })
            .collect();
        Some(Self {
            edges,
            padded,
            trees,
        })
    }

    /// Bin indices of the rows of `r` into `q` (NaN to 255: right at every split, as the
    /// float walk sends it). Edges are padded to 255 with +inf so the search is a fixed
    /// 8-step branch-free bisection.
    pub(super) fn quantise(&self, r: &[f32], q: &mut Vec<u8>) {
        let nf = self.edges.len();
        q.clear();
        q.resize(r.len(), 0);
        for (row, qr) in r.chunks(nf).zip(q.chunks_mut(nf)) {
            for ((x, e), o) in row.iter().zip(&self.padded).zip(qr.iter_mut()) {
                let mut lo = 0usize;
                for step in [128usize, 64, 32, 16, 8, 4, 2, 1] {
                    lo += ((e[lo + step - 1] < *x) as usize) * step;
                }
                *o = if x.is_nan() { 255 } else { lo as u8 };
            }
        }
    }
}

impl BTree {
    pub(super) fn add_block(&self, q: &[u8], nf: usize, o: &mut [f32]) {
        let nodes = &self.nodes[..];
        let n = o.len();
        let mut k0 = 0;
        while k0 < n {
            // A full group of lanes; past the end the last row is walked again and dropped.
            let base: [usize; LANES] = std::array::from_fn(|l| (k0 + l).min(n - 1) * nf);
            let mut cur = [0u32; LANES];
            loop {
                let mut moved = 0u32;
                for l in 0..LANES {
                    let c = cur[l];
                    let nd = nodes[c as usize];
                    let x = q[base[l] + nd.feature as usize];
                    let next = nd.left + (x > nd.bin) as u32;
                    moved |= next ^ c;
                    cur[l] = next;
                }
                if moved == 0 {
                    break;
                }
            }
            for l in 0..LANES.min(n - k0) {
                o[k0 + l] += self.value[cur[l] as usize];
            }
            k0 += LANES;
        }
    }
}
