//! Prediction on float features, [`LANES`] rows walked down a tree together.

use super::Tree;

/// Rows walked down a tree together by [`RandomForest::predict_proba`].
pub const LANES: usize = 8;

#[derive(Clone, Copy)]
#[repr(C)]
pub(super) struct PNode {
    feature: u32,
    threshold: f32,
    child: [u32; 2],
}

/// A tree in one array of 16-byte nodes, leaves as self-loops, values apart.
pub(super) struct Packed {
    nodes: Vec<PNode>,
    value: Vec<f32>,
}

impl Packed {
    // `i` indexes the tree's four parallel arrays.
    #[allow(clippy::needless_range_loop)]
    pub(super) fn new(t: &Tree) -> Self {
        let n = t.feature.len();
        let mut nodes = Vec::with_capacity(n);
        let mut value = vec![0f32; n];
        for i in 0..n {
            if t.feature[i] < 0 {
                nodes.push(PNode {
                    feature: 0,
                    threshold: f32::INFINITY,
                    child: [i as u32, i as u32],
                });
                value[i] = t.threshold[i];
            } else {
                nodes.push(PNode {
                    feature: t.feature[i] as u32,
                    threshold: t.threshold[i],
                    child: [t.left[i], t.right[i]],
                });
            }
        }
        Self { nodes, value }
    }

    /// Adds this tree's leaf value of every row of `r` to `o`.
    pub(super) fn add_block(&self, r: &[f32], nf: usize, o: &mut [f32]) {
        let nodes = &self.nodes[..];
        let mut k0 = 0;
        while k0 < o.len() {
            let w = LANES.min(o.len() - k0);
            let mut cur = [0u32; LANES];
            loop {
                let mut moved = false;
                for l in 0..w {
                    let c = cur[l] as usize;
                    let nd = nodes[c];
                    let x = r[(k0 + l) * nf + nd.feature as usize];
                    // x <= t goes to child 0 (a leaf's +inf sends any finite x to itself;
                    // NaN goes right, as in `Tree::predict`, and a leaf's right is itself).
                    #[allow(clippy::neg_cmp_op_on_partial_ord)]
                    let next = nd.child[!(x <= nd.threshold) as usize];
                    moved |= next as usize != c;
                    cur[l] = next;
                }
                if !moved {
                    break;
                }
            }
            for l in 0..w {
                o[k0 + l] += self.value[cur[l] as usize];
            }
            k0 += w;
        }
    }
}
