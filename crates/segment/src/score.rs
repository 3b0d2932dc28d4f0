//! Segmentation scoring: how well a predicted label volume matches a ground truth.
//!
//! Everything derives from one contingency table (voxel counts of every (pred, gt) label
//! pair, background 0 included), built in parallel with run-length accumulation, so scoring a
//! 1000^3 volume costs one pass and a few thousand table entries. Definitions follow
//! `shared/design/reconstruction.md`:
//! - `ari`: adjusted Rand index over all voxels, background being one more cluster, computed
//!   with scikit-learn's pair-confusion formula in exact 128-bit integers;
//! - `mean_iou`: mean over ground-truth grains of the best IoU with any predicted grain;
//!   `frac_iou_gt_05` / `frac_iou_gt_09`: fraction of ground-truth grains with best IoU > 0.5 / 0.9;
//! - `sa50`, `msa`, `f1_50`: one-to-one matching at IoU >= t; SA(t) = TP / (TP + FP + FN),
//!   mSA = mean SA over t = 0.50, 0.55, ..., 0.95 (the DSB 2018 / StarDist "average precision");
//! - `vi_split` = H(pred | gt), `vi_merge` = H(gt | pred) in bits (variation of information,
//!   Meila 2007; the two halves as in `skimage.metrics.variation_of_information`);
//! - `n_split`: ground-truth grains covered >= 10 % each by >= 2 predicted grains; `n_merged`:
//!   predicted grains holding >= 10 % of each of >= 2 ground-truth grains;
//! - `foreground_accuracy`: fraction of voxels where both agree on solid (label > 0) vs pore.
//!
//! One-to-one matching needs no Hungarian step for t >= 0.5: two disjoint ground-truth grains
//! can both reach IoU >= 0.5 with one prediction only if each is exactly half of it, with IoU
//! exactly 0.5, so any maximal matching on the pairs with IoU >= t is maximum. Pairs are taken
//! greedily by decreasing IoU (ties by ground-truth then predicted label), deterministically.

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, Connectivity, Shape};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};

/// Sparse contingency table of two label volumes.
#[derive(Clone, Debug)]
pub struct Contingency {
    /// ((pred label, gt label), voxel count), sorted by key.
    pub pairs: Vec<((u32, u32), u64)>,
    /// Voxels per predicted label (0 = background). Ordered maps: the scores sum over them,
    /// and a hash map's per-process random order changed mean_iou in the 9th digit from one
    /// run to the next (floating-point sums depend on their order).
    pub pred_sizes: BTreeMap<u32, u64>,
    /// Voxels per ground-truth label.
    pub gt_sizes: BTreeMap<u32, u64>,
    /// Total voxels.
    pub n: u64,
}

/// Builds the contingency table of `pred` vs `gt`.
pub fn contingency(pred: &[u32], gt: &[u32]) -> Result<Contingency> {
    if pred.len() != gt.len() {
        return Err(SegmentError::ShapeMismatch {
            len: pred.len(),
            shape: [1, 1, gt.len()],
            expected: gt.len(),
        });
    }
    let map = pred
        .par_chunks(1 << 18)
        .zip(gt.par_chunks(1 << 18))
        .fold(HashMap::<(u32, u32), u64>::new, |mut m, (p, g)| {
            let mut cur = (p[0], g[0]);
            let mut run = 0u64;
            for (&a, &b) in p.iter().zip(g) {
                if (a, b) == cur {
                    run += 1;
                } else {
                    *m.entry(cur).or_default() += run;
                    cur = (a, b);
                    run = 1;
                }
            }
            *m.entry(cur).or_default() += run;
            m
        })
        .reduce(HashMap::new, |mut a, b| {
            for (k, v) in b {
                *a.entry(k).or_default() += v;
            }
            a
        });
    let mut pairs: Vec<((u32, u32), u64)> = map.into_iter().filter(|p| p.1 > 0).collect();
    pairs.sort_unstable();
    let mut pred_sizes = BTreeMap::new();
    let mut gt_sizes = BTreeMap::new();
    for &((p, g), c) in &pairs {
        *pred_sizes.entry(p).or_default() += c;
        *gt_sizes.entry(g).or_default() += c;
    }
    Ok(Contingency {
        pairs,
        pred_sizes,
        gt_sizes,
        n: pred.len() as u64,
    })
}

/// The contingency table of two volumes from the tables of their pieces (slabs of the same
/// z ranges): the scores of a volume too large to hold, streamed piece by piece.
pub fn merge_contingency(parts: impl IntoIterator<Item = Contingency>) -> Contingency {
    let mut pairs: BTreeMap<(u32, u32), u64> = BTreeMap::new();
    let mut n = 0;
    for t in parts {
        n += t.n;
        for (k, c) in t.pairs {
            *pairs.entry(k).or_default() += c;
        }
    }
    let mut pred_sizes = BTreeMap::new();
    let mut gt_sizes = BTreeMap::new();
    for (&(p, g), &c) in &pairs {
        *pred_sizes.entry(p).or_default() += c;
        *gt_sizes.entry(g).or_default() += c;
    }
    Contingency {
        pairs: pairs.into_iter().collect(),
        pred_sizes,
        gt_sizes,
        n,
    }
}

/// All scores of a comparison; serialises to the JSON of `grainbreak score`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Score {
    /// Predicted grains (distinct non-zero labels present).
    pub n_pred: u64,
    /// Ground-truth grains (after connected components when the ground truth is a mask).
    pub n_gt: u64,
    /// n_pred - n_gt.
    pub count_error: i64,
    /// (n_pred - n_gt) / n_gt; null when there is no ground-truth grain.
    pub count_error_rel: Option<f64>,
    /// Adjusted Rand index over voxels (background included).
    pub ari: f64,
    /// Mean best-match IoU over ground-truth grains; null without ground-truth grains.
    pub mean_iou: Option<f64>,
    /// Fraction of ground-truth grains with best IoU > 0.5.
    pub frac_iou_gt_05: Option<f64>,
    /// Fraction of ground-truth grains with best IoU > 0.9.
    pub frac_iou_gt_09: Option<f64>,
    /// SA at IoU 0.5 after one-to-one matching.
    pub sa50: f64,
    /// Mean SA over IoU 0.50..0.95.
    pub msa: f64,
    /// F1 at IoU 0.5.
    pub f1_50: f64,
    /// H(pred | gt) in bits: over-segmentation.
    pub vi_split: f64,
    /// H(gt | pred) in bits: under-segmentation.
    pub vi_merge: f64,
    /// Ground-truth grains split (>= 10 % each in >= 2 predictions).
    pub n_split: u64,
    /// Predicted grains merging >= 2 ground-truth grains (>= 10 % of each).
    pub n_merged: u64,
    /// Fraction of voxels with the same solid/pore state.
    pub foreground_accuracy: f64,
    /// True when the ground truth was a binary mask and its connected components were used.
    pub gt_is_mask: bool,
    /// Voxels compared.
    pub n_voxels: u64,
}

/// How to read the ground truth.
#[derive(Clone, Copy, Debug)]
pub struct ScoreOptions {
    /// `Some(true)`: the ground truth is a binary mask (non-zero = solid) and its connected
    /// components are the reference grains; `Some(false)`: it is a label volume; `None`: decide
    /// automatically (a mask when it holds exactly one non-zero value).
    pub gt_is_mask: Option<bool>,
    /// Connectivity of the connected components of a mask ground truth.
    pub mask_connectivity: Connectivity,
}

impl Default for ScoreOptions {
    fn default() -> Self {
        Self {
            gt_is_mask: None,
            mask_connectivity: Connectivity::Six,
        }
    }
}

/// Scores `pred` against `gt` (both `shape`, C order). See the module docs for definitions.
pub fn score(pred: &[u32], gt: &[u32], shape: Shape, opts: ScoreOptions) -> Result<Score> {
    check_shape(pred.len(), shape)?;
    check_shape(gt.len(), shape)?;
    let is_mask = match opts.gt_is_mask {
        Some(b) => b,
        None => {
            let first = crate::grey::first_where(gt, |&v| v != 0).map(|i| gt[i]);
            match first {
                Some(v) => crate::grey::first_where(gt, |&w| w != 0 && w != v).is_none(),
                None => false,
            }
        }
    };
    let table = if is_mask {
        let m: Vec<bool> = gt.par_iter().map(|&v| v != 0).collect();
        let (cc, _) = crate::label::label(&m, shape, opts.mask_connectivity)?;
        contingency(pred, &cc)?
    } else {
        contingency(pred, gt)?
    };
    Ok(score_table(&table, is_mask))
}

/// Binomial-free helpers: sum of squares of counts, exact.
fn sum_sq<'a>(it: impl Iterator<Item = &'a u64>) -> i128 {
    it.map(|&c| (c as i128) * (c as i128)).sum()
}

/// Adjusted Rand index from a contingency table (scikit-learn's `adjusted_rand_score`).
pub fn adjusted_rand_index(t: &Contingency) -> f64 {
    let n = t.n as i128;
    let ss = sum_sq(t.pairs.iter().map(|p| &p.1));
    let sp = sum_sq(t.pred_sizes.values());
    let sg = sum_sq(t.gt_sizes.values());
    let tp = ss - n;
    let fp = sp - ss;
    let fn_ = sg - ss;
    let tn = n * n - fp - fn_ - ss;
    if fn_ == 0 && fp == 0 {
        return 1.0;
    }
    let num = 2.0 * ((tp as f64) * (tn as f64) - (fn_ as f64) * (fp as f64));
    let den = ((tp + fn_) as f64) * ((fn_ + tn) as f64) + ((tp + fp) as f64) * ((fp + tn) as f64);
    num / den
}

/// (H(pred | gt), H(gt | pred)) in bits.
pub fn variation_of_information(t: &Contingency) -> (f64, f64) {
    let n = t.n as f64;
    let (mut h_p_g, mut h_g_p) = (0.0, 0.0);
    for &((p, g), c) in &t.pairs {
        let pij = c as f64 / n;
        let pg = t.gt_sizes[&g] as f64 / n;
        let pp = t.pred_sizes[&p] as f64 / n;
        h_p_g -= pij * (pij / pg).log2();
        h_g_p -= pij * (pij / pp).log2();
    }
    (h_p_g.max(0.0), h_g_p.max(0.0))
}

/// Scores from a contingency table (see [`score`]).
pub fn score_table(t: &Contingency, gt_is_mask: bool) -> Score {
    let n_pred = t.pred_sizes.keys().filter(|&&k| k != 0).count() as u64;
    let n_gt = t.gt_sizes.keys().filter(|&&k| k != 0).count() as u64;
    let ari = adjusted_rand_index(t);
    let (vi_split, vi_merge) = variation_of_information(t);
    // IoU of every overlapping grain pair.
    let mut ious: Vec<(f64, u32, u32)> = Vec::new();
    let mut best: HashMap<u32, f64> = HashMap::new();
    let mut split_count: HashMap<u32, u32> = HashMap::new();
    let mut merge_count: HashMap<u32, u32> = HashMap::new();
    let mut fg_agree = 0u64;
    for &((p, g), c) in &t.pairs {
        if (p == 0) == (g == 0) {
            fg_agree += c;
        }
        if p == 0 || g == 0 {
            continue;
        }
        let (sp, sg) = (t.pred_sizes[&p], t.gt_sizes[&g]);
        let iou = c as f64 / (sp + sg - c) as f64;
        ious.push((iou, g, p));
        let e = best.entry(g).or_insert(0.0);
        *e = e.max(iou);
        if c * 10 >= sg {
            *split_count.entry(g).or_default() += 1;
            *merge_count.entry(p).or_default() += 1;
        }
    }
    let gt_labels: Vec<u32> = t.gt_sizes.keys().cloned().filter(|&k| k != 0).collect();
    let (mean_iou, f05, f09) = if n_gt > 0 {
        let b: Vec<f64> = gt_labels
            .iter()
            .map(|g| best.get(g).cloned().unwrap_or(0.0))
            .collect();
        let k = b.len() as f64;
        (
            Some(b.iter().sum::<f64>() / k),
            Some(b.iter().filter(|&&v| v > 0.5).count() as f64 / k),
            Some(b.iter().filter(|&&v| v > 0.9).count() as f64 / k),
        )
    } else {
        (None, None, None)
    };
    ious.sort_by(|a, b| {
        b.0.partial_cmp(&a.0)
            .unwrap()
            .then(a.1.cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    let tp_at = |thr: f64| -> u64 {
        let mut used_g = std::collections::HashSet::new();
        let mut used_p = std::collections::HashSet::new();
        let mut tp = 0;
        for &(iou, g, p) in &ious {
            if iou < thr - 1e-12 {
                break;
            }
            if !used_g.contains(&g) && !used_p.contains(&p) {
                used_g.insert(g);
                used_p.insert(p);
                tp += 1;
            }
        }
        tp
    };
    let sa = |tp: u64| -> f64 {
        let den = n_pred + n_gt - tp;
        if den == 0 {
            1.0
        } else {
            tp as f64 / den as f64
        }
    };
    let thresholds: Vec<f64> = (0..10).map(|k| 0.5 + 0.05 * k as f64).collect();
    let sas: Vec<f64> = thresholds.iter().map(|&th| sa(tp_at(th))).collect();
    let tp50 = tp_at(0.5);
    let f1_50 = if n_pred + n_gt == 0 {
        1.0
    } else {
        2.0 * tp50 as f64 / (n_pred + n_gt) as f64
    };
    let merged_gt_per_pred = |p: &u32| merge_count.get(p).cloned().unwrap_or(0);
    // A predicted grain is a merge when >= 2 gt grains each put >= 10 % of their voxels in it.
    let n_merged = t
        .pred_sizes
        .keys()
        .filter(|&&p| p != 0 && merged_gt_per_pred(&p) >= 2)
        .count() as u64;
    let n_split = gt_labels
        .iter()
        .filter(|g| split_count.get(g).cloned().unwrap_or(0) >= 2)
        .count() as u64;
    Score {
        n_pred,
        n_gt,
        count_error: n_pred as i64 - n_gt as i64,
        count_error_rel: if n_gt > 0 {
            Some((n_pred as f64 - n_gt as f64) / n_gt as f64)
        } else {
            None
        },
        ari,
        mean_iou,
        frac_iou_gt_05: f05,
        frac_iou_gt_09: f09,
        sa50: sas[0],
        msa: sas.iter().sum::<f64>() / sas.len() as f64,
        f1_50,
        vi_split,
        vi_merge,
        n_split,
        n_merged,
        foreground_accuracy: fg_agree as f64 / t.n as f64,
        gt_is_mask,
        n_voxels: t.n,
    }
}

/// Plane `z` of a volume as a one-slice volume `[1, ny, nx]` (for 2D scoring).
pub fn slice_z<T: Copy>(data: &[T], shape: Shape, z: usize) -> Result<(Vec<T>, Shape)> {
    check_shape(data.len(), shape)?;
    if z >= shape[0] {
        return Err(SegmentError::InvalidParameter {
            name: "slice",
            reason: format!("z = {z} is outside 0..{}", shape[0]),
        });
    }
    let plane = shape[1] * shape[2];
    Ok((
        data[z * plane..(z + 1) * plane].to_vec(),
        [1, shape[1], shape[2]],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(pred: &[u32], gt: &[u32]) -> Score {
        score(
            pred,
            gt,
            [1, 1, pred.len()],
            ScoreOptions {
                gt_is_mask: Some(false),
                ..Default::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn ari_matches_sklearn_values() {
        // sklearn.metrics.adjusted_rand_score(true, pred):
        //   ([0,0,1,1],[0,0,1,1]) = 1.0; ([0,0,1,1],[0,0,1,2]) = 0.5714285714285714;
        //   ([0,0,1,1],[0,1,0,1]) = -0.5; ([0,0,0,0],[0,1,2,3]) = 0.0;
        //   ([0,0,0,1,1,1],[0,0,1,1,2,2]) = 0.24242424242424243
        assert_eq!(s(&[0, 0, 1, 1], &[0, 0, 1, 1]).ari, 1.0);
        assert!((s(&[0, 0, 1, 2], &[0, 0, 1, 1]).ari - 0.5714285714285714).abs() < 1e-12);
        assert!((s(&[0, 1, 0, 1], &[0, 0, 1, 1]).ari + 0.5).abs() < 1e-12);
        assert!((s(&[0, 1, 2, 3], &[0, 0, 0, 0]).ari - 0.0).abs() < 1e-12);
        assert!(
            (s(&[0, 0, 1, 1, 2, 2], &[0, 0, 0, 1, 1, 1]).ari - 0.24242424242424243).abs() < 1e-12
        );
        // Label permutation does not matter.
        assert_eq!(s(&[5, 5, 9, 9], &[0, 0, 1, 1]).ari, 1.0);
    }

    /// Issue 16 item 8: the same inputs give bit-identical scores (the sums over labels run
    /// in label order). 300 grains of sizes 1..300 voxels, each predicted with one voxel
    /// moved to the background: 300 different IoUs whose float sum depends on the order.
    #[test]
    fn scores_are_bit_identical_from_call_to_call() {
        let (mut gt, mut pred) = (vec![], vec![]);
        for g in 1..=300u32 {
            for i in 0..g {
                gt.push(g);
                pred.push(if i == 0 { 0 } else { g + 1000 });
            }
        }
        let first = s(&pred, &gt);
        let want: f64 = (1..=300).map(|g| (g - 1) as f64 / g as f64).sum::<f64>() / 300.0;
        assert!((first.mean_iou.unwrap() - want).abs() < 1e-12);
        for _ in 0..20 {
            let r = s(&pred, &gt);
            assert_eq!(
                r.mean_iou.unwrap().to_bits(),
                first.mean_iou.unwrap().to_bits()
            );
            assert_eq!(r.vi_split.to_bits(), first.vi_split.to_bits());
            assert_eq!(r.vi_merge.to_bits(), first.vi_merge.to_bits());
        }
    }

    #[test]
    fn iou_matching_and_counts_by_hand() {
        // gt: grain 1 = voxels 0..4, grain 2 = 4..8, background 8..10.
        // pred: 7 = 0..3 (IoU 3/4 with g1), 8 = 3..8 (IoU 4/5 with g2, 1/8 with g1), bg 8..10.
        let gt = [1, 1, 1, 1, 2, 2, 2, 2, 0, 0];
        let pred = [7, 7, 7, 8, 8, 8, 8, 8, 0, 0];
        let r = s(&pred, &gt);
        assert_eq!((r.n_pred, r.n_gt, r.count_error), (2, 2, 0));
        assert!((r.mean_iou.unwrap() - (0.75 + 0.8) / 2.0).abs() < 1e-12);
        assert_eq!(r.frac_iou_gt_05, Some(1.0));
        assert_eq!(r.frac_iou_gt_09, Some(0.0));
        // Both matched at 0.5..0.75 (3/4 >= 0.75), g2 alone at 0.80, none above.
        // SA: t=.50,.55,.60,.65,.70,.75 -> 1; t=.80 -> 1/3; t>=.85 -> 0.
        assert_eq!(r.sa50, 1.0);
        assert!((r.msa - (6.0 + 1.0 / 3.0) / 10.0).abs() < 1e-12);
        assert_eq!(r.f1_50, 1.0);
        // Pred 8 holds 1/4 of g1 and all of g2: a merge; g1 is split 3/4 + 1/4.
        assert_eq!((r.n_merged, r.n_split), (1, 1));
        assert_eq!(r.foreground_accuracy, 1.0);
    }

    #[test]
    fn vi_by_hand() {
        // gt one cluster of 4, pred splits it 2 + 2: H(pred|gt) = 1 bit, H(gt|pred) = 0.
        let r = s(&[1, 1, 2, 2], &[3, 3, 3, 3]);
        assert!((r.vi_split - 1.0).abs() < 1e-12);
        assert!(r.vi_merge.abs() < 1e-12);
        // Swapped roles: merge.
        let r = s(&[3, 3, 3, 3], &[1, 1, 2, 2]);
        assert!((r.vi_merge - 1.0).abs() < 1e-12 && r.vi_split.abs() < 1e-12);
        // Independent 2x2 split of 4 voxels: each conditional entropy 1 bit.
        let r = s(&[1, 2, 1, 2], &[1, 1, 2, 2]);
        assert!((r.vi_split - 1.0).abs() < 1e-12 && (r.vi_merge - 1.0).abs() < 1e-12);
    }

    #[test]
    fn binary_mask_ground_truth_uses_components() {
        // Mask with two separate blobs (values 255); pred labels them 1 and 2 and misses one voxel.
        let gt = [255, 255, 0, 255, 255, 255, 0, 0];
        let pred = [1, 1, 0, 2, 2, 0, 0, 0];
        let r = score(&pred, &gt, [1, 1, 8], ScoreOptions::default()).unwrap();
        assert!(r.gt_is_mask);
        assert_eq!(r.n_gt, 2);
        assert!((r.foreground_accuracy - 7.0 / 8.0).abs() < 1e-12);
        assert!((r.mean_iou.unwrap() - (1.0 + 2.0 / 3.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn empty_prediction_scores_zero_and_shapes_must_match() {
        let r = s(&[0, 0, 0, 0], &[1, 1, 2, 2]);
        assert_eq!(r.sa50, 0.0);
        assert_eq!(r.mean_iou, Some(0.0));
        assert!(score(&[0; 4], &[0; 5], [1, 1, 4], ScoreOptions::default()).is_err());
        let (sl, sh) = slice_z(&[1u32, 2, 3, 4, 5, 6, 7, 8], [2, 2, 2], 1).unwrap();
        assert_eq!((sl, sh), (vec![5, 6, 7, 8], [1, 2, 2]));
        assert!(slice_z(&[0u32; 8], [2, 2, 2], 2).is_err());
    }
}
