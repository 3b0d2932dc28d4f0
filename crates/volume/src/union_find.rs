//! Disjoint sets (union-find) with path halving, the one implementation of the workspace
//! (connected-component labelling, z-stitching of slice masks, bond-graph fragments).
//!
//! Invariant: the root of a set is its smallest element. The result therefore never depends on
//! the order of the unions: components labelled in raster order of their first voxel, tracks
//! named by their earliest section, fragments numbered by their smallest block, with any number
//! of threads. Path halving alone bounds a find by O(log n) amortised (Tarjan & van Leeuwen
//! 1984), which is enough here; union by size would give up the smallest-root rule.

/// An element index: `u32` where memory matters (one per provisional label), else `usize`.
pub trait SetIndex: Copy + Ord {
    /// The index as `usize`.
    fn index(self) -> usize;
}

impl SetIndex for u32 {
    #[inline]
    fn index(self) -> usize {
        self as usize
    }
}

impl SetIndex for usize {
    #[inline]
    fn index(self) -> usize {
        self
    }
}

/// The root of `a` in the forest `parent` (`parent[r] == r` at a root), halving the path.
#[inline]
pub fn find<I: SetIndex>(parent: &mut [I], mut a: I) -> I {
    while parent[a.index()] != a {
        let g = parent[parent[a.index()].index()];
        parent[a.index()] = g;
        a = g;
    }
    a
}

/// Joins the sets of `a` and `b` under the smaller root; `false` if they were one set already.
#[inline]
pub fn union<I: SetIndex>(parent: &mut [I], a: I, b: I) -> bool {
    let (ra, rb) = (find(parent, a), find(parent, b));
    match ra.cmp(&rb) {
        std::cmp::Ordering::Less => parent[rb.index()] = ra,
        std::cmp::Ordering::Greater => parent[ra.index()] = rb,
        std::cmp::Ordering::Equal => return false,
    }
    true
}

/// A forest over `0..n` (the owning form of [`find`] and [`union`]).
#[derive(Clone, Debug)]
pub struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    /// `n` singletons.
    pub fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
        }
    }
    /// The root (smallest element) of `x`'s set.
    pub fn find(&mut self, x: usize) -> usize {
        find(&mut self.parent, x)
    }
    /// Joins the sets of `a` and `b`; `false` if they were one set already.
    pub fn union(&mut self, a: usize, b: usize) -> bool {
        union(&mut self.parent, a, b)
    }
}

/// Component label of each of `n` nodes given the edges: labels 0.. in order of each
/// component's smallest node.
///
/// # Examples
///
/// ```
/// use grainbreak_volume::union_find::components;
/// // 0-1-2, 3-4, 5 alone.
/// assert_eq!(components(6, [(2, 1), (0, 1), (4, 3)]), vec![0, 0, 0, 1, 1, 2]);
/// ```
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_on_hand_built_graphs() {
        // 0-1-2, 3-4, 5 alone, 6-7-8-6 cycle.
        let l = components(9, [(0, 1), (1, 2), (3, 4), (6, 7), (7, 8), (8, 6)]);
        assert_eq!(l, vec![0, 0, 0, 1, 1, 2, 3, 3, 3]);
        // A chain given backwards is still one component.
        let l = components(5, [(4, 3), (3, 2), (2, 1), (1, 0)]);
        assert!(l.iter().all(|&x| x == 0));
        // No edges: every node its own set.
        assert_eq!(components(4, []), vec![0, 1, 2, 3]);
        // Self-loops and duplicate edges change nothing.
        assert_eq!(components(3, [(0, 0), (1, 2), (2, 1)]), vec![0, 1, 1]);
    }

    #[test]
    fn the_root_is_the_smallest_element_whatever_the_union_order() {
        let edges = [(7u32, 3u32), (9, 7), (5, 9), (3, 8), (2, 6)];
        let mut orders = vec![edges.to_vec()];
        orders.push(edges.iter().rev().copied().collect());
        orders.push(edges.iter().map(|&(a, b)| (b, a)).collect());
        for order in orders {
            let mut p: Vec<u32> = (0..10).collect();
            for (a, b) in order {
                union(&mut p, a, b);
            }
            for x in [3u32, 5, 7, 8, 9] {
                assert_eq!(find(&mut p, x), 3);
            }
            assert_eq!(find(&mut p, 6), 2);
            assert_eq!(find(&mut p, 4), 4);
            assert!(!union(&mut p, 9, 8), "already one set");
        }
    }
}
