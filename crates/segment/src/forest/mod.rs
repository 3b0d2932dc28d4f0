//! A small deterministic random forest for two classes (Breiman 2001), the classifier of
//! ilastik's and Trainable Weka Segmentation's pixel classification.
//!
//! Why our own: no random-forest crate is in this workspace's dependency set, and the
//! foreground classifier needs three things a generic one does not promise: results
//! identical for any thread count, a model file whose format we own (written atomically,
//! versioned, checked on load), and prediction fast enough to run on every voxel of a scan.
//!
//! Training: each tree is grown on a bootstrap sample (n draws with replacement) by CART with
//! the Gini impurity; at every node `mtry` features (default floor(sqrt(F)), Breiman's and
//! scikit-learn's choice) are drawn at random and the best split among them is kept. Split
//! search uses per-feature histograms over at most 256 quantile bins of the training values
//! (the approach of LightGBM and scikit-learn's histogram estimators), so a node costs
//! O(samples x mtry); thresholds are actual training values, so prediction compares raw
//! feature values and needs no binning. A leaf stores the fraction of class-1 samples; the
//! forest's probability is the mean over trees (scikit-learn's `predict_proba`).
//!
//! Determinism: every tree has its own random stream, seeded from the forest seed and the
//! tree index (SplitMix64), trees are grown independently in parallel and collected in
//! order; prediction sums tree outputs in tree order. Ties between splits keep the first in
//! the (random but seeded) feature order, then the lowest threshold.

use crate::error::{Result, SegmentError};
use rayon::prelude::*;

mod binned;
mod packed;
use binned::Binned;
use packed::Packed;
pub use packed::LANES;

/// Forest hyper-parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ForestParams {
    /// Number of trees (ilastik's default 100).
    pub n_trees: usize,
    /// Features tried per split; `None` = floor(sqrt(n_features)).
    pub mtry: Option<usize>,
    /// Minimum samples (counted with bootstrap repeats) in a leaf.
    pub min_samples_leaf: usize,
    /// Maximum depth (a guard against degenerate data; trees normally stop on purity or
    /// leaf size long before).
    pub max_depth: usize,
    /// Quantile bins per feature for the split search (2..=256).
    pub n_bins: usize,
    /// Seed of all random choices.
    pub seed: u64,
}

impl Default for ForestParams {
    fn default() -> Self {
        Self {
            n_trees: 100,
            mtry: None,
            min_samples_leaf: 5,
            max_depth: 40,
            n_bins: 256,
            seed: 1,
        }
    }
}

/// One tree in flat arrays. Node 0 is the root. An internal node sends a sample to `left[i]`
/// when `x[feature[i]] <= threshold[i]`, else to `right[i]`; a leaf has `feature[i] == -1`
/// and stores its class-1 probability in `threshold[i]`. Children always have larger indices
/// than their parent (checked on load), so traversal terminates.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tree {
    /// Split feature, -1 for a leaf.
    pub feature: Vec<i32>,
    /// Split threshold, or the leaf probability.
    pub threshold: Vec<f32>,
    /// Left child (0 for a leaf).
    pub left: Vec<u32>,
    /// Right child (0 for a leaf).
    pub right: Vec<u32>,
}

impl Tree {
    /// Class-1 probability of one row (the reference walk; the forest's batched walks
    /// return exactly this).
    #[inline]
    pub fn predict(&self, row: &[f32]) -> f32 {
        let mut i = 0usize;
        loop {
            let f = self.feature[i];
            if f < 0 {
                return self.threshold[i];
            }
            i = if row[f as usize] <= self.threshold[i] {
                self.left[i]
            } else {
                self.right[i]
            } as usize;
        }
    }

    fn check(&self, n_features: usize) -> std::result::Result<(), String> {
        let n = self.feature.len();
        if n == 0 || self.threshold.len() != n || self.left.len() != n || self.right.len() != n {
            return Err(format!(
                "arrays of different lengths ({} / {} / {} / {})",
                n,
                self.threshold.len(),
                self.left.len(),
                self.right.len()
            ));
        }
        for i in 0..n {
            let f = self.feature[i];
            if f < 0 {
                if f != -1 || !(0.0..=1.0).contains(&self.threshold[i]) {
                    return Err(format!("node {i}: bad leaf ({f}, {})", self.threshold[i]));
                }
                continue;
            }
            if f as usize >= n_features || !self.threshold[i].is_finite() {
                return Err(format!(
                    "node {i}: feature {f} / threshold {}",
                    self.threshold[i]
                ));
            }
            let (l, r) = (self.left[i] as usize, self.right[i] as usize);
            if l <= i || r <= i || l >= n || r >= n {
                return Err(format!("node {i}: children {l}, {r} out of order or range"));
            }
        }
        Ok(())
    }
}

/// A trained forest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RandomForest {
    /// Features per sample.
    pub n_features: usize,
    /// Parameters it was trained with.
    pub params: ForestParams,
    /// The trees.
    pub trees: Vec<Tree>,
}

/// SplitMix64 (Steele, Lea & Flood 2014): tiny, fast, and fully specified here, so a model
/// is reproducible across versions of any random-number crate.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A stream from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform integer in 0..n (n > 0), by Lemire's multiply-shift (bias below 2^-32 for
    /// the n used here).
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }
}

/// Per-feature bin edges: sorted distinct training values at the quantiles. A value `v` falls
/// in bin `#(edges < v)`, so "bin <= b" is exactly "v <= edges[b]".
fn bin_edges(col: &mut [f32], n_bins: usize) -> Vec<f32> {
    col.sort_by(|a, b| a.total_cmp(b));
    let n = col.len();
    let mut e: Vec<f32> = (1..n_bins)
        .map(|k| col[((k as u128 * n as u128) / n_bins as u128) as usize])
        .collect();
    e.dedup();
    // The largest value as an edge would put nothing above it: drop it.
    if e.last() == col.last() {
        e.pop();
    }
    e
}

struct Node {
    lo: usize,
    hi: usize,
    depth: usize,
    slot: usize,
}

/// Trains a forest on `n` samples of `n_features` values, row-major in `x`, with labels `y`
/// (false = class 0). Fails on empty or non-finite input, a single class, or bad parameters.
pub fn fit(
    x: &[f32],
    n_features: usize,
    y: &[bool],
    params: &ForestParams,
) -> Result<RandomForest> {
    let bad = |name: &'static str, reason: String| SegmentError::InvalidParameter { name, reason };
    let n = y.len();
    if n == 0 || n_features == 0 || x.len() != n * n_features {
        return Err(bad(
            "training data",
            format!("{} values for {n} samples x {n_features} features", x.len()),
        ));
    }
    if n_features > i32::MAX as usize || n > u32::MAX as usize {
        return Err(bad("training data", "too many samples or features".into()));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(SegmentError::NonFinite {
            index: i,
            value: x[i] as f64,
        });
    }
    let n1 = y.iter().filter(|&&v| v).count();
    if n1 == 0 || n1 == n {
        return Err(bad(
            "training labels",
            format!("all {n} samples are of one class: nothing to learn"),
        ));
    }
    if params.n_trees == 0 || params.n_trees > 10_000 {
        return Err(bad(
            "n_trees",
            format!("{} (use 1..=10000)", params.n_trees),
        ));
    }
    if !(2..=256).contains(&params.n_bins) {
        return Err(bad("n_bins", format!("{} (use 2..=256)", params.n_bins)));
    }
    if params.min_samples_leaf == 0 || params.max_depth == 0 {
        return Err(bad(
            "min_samples_leaf / max_depth",
            "must be at least 1".into(),
        ));
    }
    let mtry = params
        .mtry
        .unwrap_or(((n_features as f64).sqrt().floor() as usize).max(1));
    if mtry == 0 || mtry > n_features {
        return Err(bad("mtry", format!("{mtry} for {n_features} features")));
    }
    // Column-major bins.
    let cols: Vec<(Vec<f32>, Vec<u8>)> = (0..n_features)
        .into_par_iter()
        .map(|f| {
            let mut col: Vec<f32> = (0..n).map(|i| x[i * n_features + f]).collect();
            let edges = bin_edges(&mut col, params.n_bins);
            let bins = (0..n)
                .map(|i| edges.partition_point(|&e| e < x[i * n_features + f]) as u8)
                .collect();
            (edges, bins)
        })
        .collect();
    let trees = (0..params.n_trees)
        .into_par_iter()
        .map(|t| {
            grow(
                &cols,
                y,
                mtry,
                params,
                SplitMix64::new(
                    params
                        .seed
                        .wrapping_mul(0xD1B5_4A32_D192_ED03)
                        .wrapping_add(t as u64),
                ),
            )
        })
        .collect();
    Ok(RandomForest {
        n_features,
        params: ForestParams {
            mtry: Some(mtry),
            ..params.clone()
        },
        trees,
    })
}

fn grow(
    cols: &[(Vec<f32>, Vec<u8>)],
    y: &[bool],
    mtry: usize,
    p: &ForestParams,
    mut rng: SplitMix64,
) -> Tree {
    let n = y.len();
    let nf = cols.len();
    let mut idx: Vec<u32> = (0..n).map(|_| rng.below(n) as u32).collect();
    let mut tree = Tree {
        feature: vec![-1],
        threshold: vec![0.0],
        left: vec![0],
        right: vec![0],
    };
    let mut stack = vec![Node {
        lo: 0,
        hi: n,
        depth: 0,
        slot: 0,
    }];
    let mut hist = vec![[0u32; 2]; 256];
    let mut order: Vec<usize> = (0..nf).collect();
    let msl = p.min_samples_leaf;
    while let Some(node) = stack.pop() {
        let s = &mut idx[node.lo..node.hi];
        let m = s.len();
        let c1 = s.iter().filter(|&&i| y[i as usize]).count();
        let leaf_value = c1 as f32 / m as f32;
        if c1 == 0 || c1 == m || m < 2 * msl || node.depth >= p.max_depth {
            tree.threshold[node.slot] = leaf_value;
            continue;
        }
        // Parent score: sum of squared class counts / n (Gini gain is the increase of this).
        let parent = ((c1 * c1 + (m - c1) * (m - c1)) as f64) / m as f64;
        let mut best: Option<(f64, usize, usize)> = None; // (score, feature, bin)
                                                          // Partial Fisher-Yates: features in a random order; stop after mtry non-constant ones.
        let mut tried = 0;
        for k in 0..nf {
            if tried == mtry {
                break;
            }
            let j = k + rng.below(nf - k);
            order.swap(k, j);
            let f = order[k];
            let bins = &cols[f].1;
            let nb = cols[f].0.len() + 1;
            for h in hist[..nb].iter_mut() {
                *h = [0, 0];
            }
            for &i in s.iter() {
                hist[bins[i as usize] as usize][y[i as usize] as usize] += 1;
            }
            if hist[..nb].iter().filter(|h| h[0] + h[1] > 0).count() < 2 {
                continue; // constant in this node: does not count towards mtry
            }
            tried += 1;
            let (mut l0, mut l1) = (0usize, 0usize);
            for (b, h) in hist[..nb - 1].iter().enumerate() {
                l0 += h[0] as usize;
                l1 += h[1] as usize;
                let nl = l0 + l1;
                let nr = m - nl;
                if nl < msl || nr < msl {
                    continue;
                }
                let (r0, r1) = (m - c1 - l0, c1 - l1);
                let score = ((l0 * l0 + l1 * l1) as f64) / nl as f64
                    + ((r0 * r0 + r1 * r1) as f64) / nr as f64;
                if score > parent + 1e-9 && best.is_none_or(|(bs, _, _)| score > bs) {
                    best = Some((score, f, b));
                }
            }
        }
        let Some((_, f, b)) = best else {
            tree.threshold[node.slot] = leaf_value;
            continue;
        };
        // Partition: bins <= b to the left.
        let bins = &cols[f].1;
        let mut split = 0;
        for k in 0..m {
            if bins[s[k] as usize] as usize <= b {
                s.swap(k, split);
                split += 1;
            }
        }
        let (l, r) = (tree.feature.len(), tree.feature.len() + 1);
        for _ in 0..2 {
            tree.feature.push(-1);
            tree.threshold.push(0.0);
            tree.left.push(0);
            tree.right.push(0);
        }
        tree.feature[node.slot] = f as i32;
        tree.threshold[node.slot] = cols[f].0[b];
        tree.left[node.slot] = l as u32;
        tree.right[node.slot] = r as u32;
        // Right first on the stack so the left subtree is grown first (any order would do:
        // the stream is consumed in one fixed order either way).
        stack.push(Node {
            lo: node.lo + split,
            hi: node.hi,
            depth: node.depth + 1,
            slot: r,
        });
        stack.push(Node {
            lo: node.lo,
            hi: node.lo + split,
            depth: node.depth + 1,
            slot: l,
        });
    }
    tree
}

impl RandomForest {
    /// Checks the structure (used after loading a model file).
    pub fn validate(&self) -> Result<()> {
        if self.trees.is_empty() || self.n_features == 0 {
            return Err(SegmentError::InvalidParameter {
                name: "forest",
                reason: "no tree or no feature".into(),
            });
        }
        for (t, tree) in self.trees.iter().enumerate() {
            tree.check(self.n_features)
                .map_err(|e| SegmentError::InvalidParameter {
                    name: "forest",
                    reason: format!("tree {t}: {e}"),
                })?;
        }
        Ok(())
    }

    /// Total number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.trees.iter().map(|t| t.feature.len()).sum()
    }

    /// Class-1 probability of each row of `rows` (row-major, `n_features` per row) into
    /// `out`. Trees are applied to blocks of rows one tree at a time (the tree stays in
    /// cache), summing in tree order, in parallel over blocks: the same result for any
    /// thread count.
    ///
    /// Speed: a traversal step is a chain of dependent loads (node, then the feature it
    /// reads), so one row at a time leaves the core waiting on cache latency. Here [`LANES`]
    /// rows go down a tree together, one step each per round, with leaves turned into
    /// self-loops (feature 0, threshold +inf, both children itself) so the round needs no
    /// branch per row; a round ends the walk when every lane sits on a leaf. The result is
    /// identical to walking each row alone ([`Tree`]'s semantics; tested).
    pub fn predict_proba(&self, rows: &[f32], out: &mut [f32]) -> Result<()> {
        let nf = self.n_features;
        if rows.len() != out.len() * nf {
            return Err(SegmentError::InvalidParameter {
                name: "prediction rows",
                reason: format!("{} values for {} rows of {nf}", rows.len(), out.len()),
            });
        }
        const BLOCK: usize = 512;
        let inv = 1.0 / self.trees.len() as f32;
        if let Some(b) = Binned::new(self) {
            out.par_chunks_mut(BLOCK)
                .zip(rows.par_chunks(BLOCK * nf))
                .for_each_init(Vec::new, |q, (o, r)| {
                    b.quantise(r, q);
                    o.iter_mut().for_each(|v| *v = 0.0);
                    for t in &b.trees {
                        t.add_block(q, nf, o);
                    }
                    o.iter_mut().for_each(|v| *v *= inv);
                });
            return Ok(());
        }
        let packed: Vec<Packed> = self.trees.iter().map(Packed::new).collect();
        out.par_chunks_mut(BLOCK)
            .zip(rows.par_chunks(BLOCK * nf))
            .for_each(|(o, r)| {
                o.iter_mut().for_each(|v| *v = 0.0);
                for t in &packed {
                    t.add_block(r, nf, o);
                }
                o.iter_mut().for_each(|v| *v *= inv);
            });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(n: usize, seed: u64) -> (Vec<f32>, Vec<bool>) {
        // Three features; the class is x0 + 0.5 x1 > 0.6 (x2 is noise).
        let mut r = SplitMix64::new(seed);
        let mut x = Vec::new();
        let mut y = Vec::new();
        for _ in 0..n {
            let v: Vec<f32> = (0..3)
                .map(|_| (r.next_u64() >> 40) as f32 / (1u64 << 24) as f32)
                .collect();
            y.push(v[0] + 0.5 * v[1] > 0.6);
            x.extend(v);
        }
        (x, y)
    }

    #[test]
    fn separable_data_is_classified_perfectly() {
        // Axis-aligned separation: a single split of the forest must find it, and every
        // sample away from the boundary is classified right.
        let mut r = SplitMix64::new(7);
        let n = 2000;
        let mut x = Vec::new();
        let mut y = Vec::new();
        for _ in 0..n {
            let a = (r.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
            let b = (r.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
            x.extend([a, b]);
            y.push(a > 0.5);
        }
        let p = ForestParams {
            n_trees: 20,
            min_samples_leaf: 1,
            ..Default::default()
        };
        let f = fit(&x, 2, &y, &p).unwrap();
        let mut out = vec![0f32; n];
        f.predict_proba(&x, &mut out).unwrap();
        for i in 0..n {
            assert_eq!(out[i] > 0.5, y[i], "sample {i}: {} vs {}", out[i], y[i]);
        }
        // And on fresh points off the boundary.
        let test: Vec<f32> = vec![0.1, 0.3, 0.9, 0.2, 0.45, 0.9, 0.56, 0.1];
        let mut o = vec![0f32; 4];
        f.predict_proba(&test, &mut o).unwrap();
        assert_eq!(
            o.iter().map(|&v| v > 0.5).collect::<Vec<_>>(),
            [false, true, false, true]
        );
    }

    #[test]
    fn oblique_boundary_is_learned() {
        let (x, y) = data(4000, 1);
        let f = fit(
            &x,
            3,
            &y,
            &ForestParams {
                n_trees: 30,
                ..Default::default()
            },
        )
        .unwrap();
        let (xt, yt) = data(2000, 2);
        let mut o = vec![0f32; 2000];
        f.predict_proba(&xt, &mut o).unwrap();
        let acc = o
            .iter()
            .zip(&yt)
            .filter(|(p, t)| (**p > 0.5) == **t)
            .count() as f64
            / 2000.0;
        assert!(acc > 0.97, "held-out accuracy {acc}");
    }

    #[test]
    fn deterministic_for_any_thread_count_and_seeded() {
        let (x, y) = data(3000, 3);
        let p = ForestParams {
            n_trees: 12,
            ..Default::default()
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let f = fit(&x, 3, &y, &p).unwrap();
                    let mut o = vec![0f32; 3000];
                    f.predict_proba(&x, &mut o).unwrap();
                    (f, o)
                })
        };
        let (f1, o1) = run(1);
        let (f3, o3) = run(3);
        assert_eq!(f1, f3);
        assert_eq!(o1, o3);
        let other = fit(
            &x,
            3,
            &y,
            &ForestParams {
                seed: 2,
                ..p.clone()
            },
        )
        .unwrap();
        assert_ne!(other.trees, f1.trees);
    }

    #[test]
    fn lane_walk_equals_walking_each_row_alone() {
        let (x, y) = data(3000, 5);
        let f = fit(
            &x,
            3,
            &y,
            &ForestParams {
                n_trees: 7,
                ..Default::default()
            },
        )
        .unwrap();
        // 1037 rows: blocks and lanes that do not divide evenly.
        let (xt, _) = data(1037, 6);
        let mut o = vec![0f32; 1037];
        f.predict_proba(&xt, &mut o).unwrap();
        for (i, got) in o.iter().enumerate() {
            let row = &xt[i * 3..(i + 1) * 3];
            let want = f.trees.iter().map(|t| t.predict(row)).sum::<f32>() * (1.0 / 7.0);
            assert_eq!(got.to_bits(), want.to_bits(), "row {i}");
        }
    }

    #[test]
    fn bad_training_input_is_an_error() {
        let p = ForestParams::default();
        assert!(fit(&[], 1, &[], &p).is_err());
        assert!(fit(&[0.0, 1.0], 1, &[true, true], &p).is_err());
        assert!(fit(&[0.0, f32::NAN], 1, &[true, false], &p).is_err());
        assert!(fit(&[0.0, 1.0, 2.0], 1, &[true, false], &p).is_err());
        let p0 = ForestParams { n_trees: 0, ..p };
        assert!(fit(&[0.0, 1.0], 1, &[true, false], &p0).is_err());
    }

    #[test]
    fn validate_rejects_broken_trees() {
        let (x, y) = data(500, 4);
        let mut f = fit(
            &x,
            3,
            &y,
            &ForestParams {
                n_trees: 2,
                ..Default::default()
            },
        )
        .unwrap();
        f.validate().unwrap();
        let k = f.trees[0].feature.iter().position(|&v| v >= 0).unwrap();
        f.trees[0].left[k] = k as u32; // a cycle
        assert!(f.validate().is_err());
    }
}
