//! The saddle merge: joining watershed pieces whose shared boundary on the distance map is no
//! neck, with the merge ratio chosen from the volume's own saddle ratios.
//!
//! Over-seeded watershed pieces (peak_local_max at the finest `min_distance`) meet in two
//! ways. Two pieces of one grain are cut through its body: the highest distance on their
//! boundary (the saddle) is nearly the smaller piece's maximum, ratio near 1. Two grains in
//! contact meet at a neck or a contact facet: the ratio is lower. How much lower depends on the
//! packing, and that decides which merge ratio is safe:
//!
//! - **necked contacts** (grains touching at rounded contacts, as in grainbreak's own phantom,
//!   and lobed grains whose lobes are cut by the over-seeding): the contact ratios form a
//!   population well below 1 (mostly 0.05-0.55), the within-grain cuts one near 1, and the
//!   band between holds few pairs. A ratio in that empty band ([`SADDLE_RATIO_NECKED`])
//!   merges the cuts (including lobes joined by a shallow waist) and no contact.
//! - **flush contacts** (grains pressed together along whole flat facets, as the Voronoi cells
//!   of `bench/segment/gen2.py`): contact ratios spread continuously up to 1 and the band is as
//!   full as the low range; only ratios of a body cut are safe to merge
//!   ([`SADDLE_RATIO_FLUSH`]).
//!
//! [`choose_saddle_ratio`] reads which case a volume is from the density of pairs in the band
//! against the density below it, and ramps the ratio between the two values. Only band pairs
//! whose saddle lies at least [`SADDLE_MIN_DYNAMIC`] below the smaller maximum count: on
//! small grains (distance maxima of 4-5 voxels) the distance map's voxel steps alone put cuts
//! through a body into the band, and those say nothing about the contacts. Measured with the
//! default markers (bench/segment/README-matrix.md): the density is 0.29-0.42 on grainbreak's
//! dense phantom (three seeds), 0.29 on the real furan-sand crop and 0.43 on spam's snow
//! scan, and 0.82-1.53 on the fifteen dense gen2 cases.

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, Shape};
use grainbreak_volume::union_find::{find, union};
use rayon::prelude::*;
use std::collections::HashMap;

/// Hasher for packed label pairs (`a << 32 | b`): the splitmix64 finaliser, so that every key
/// bit reaches the low bits the table indexes by. SipHash costs several times more per
/// boundary face and the keys are not attacker-controlled.
#[derive(Default, Clone, Copy)]
struct PairHasher(u64);

impl std::hash::Hasher for PairHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u64(&mut self, k: u64) {
        let mut z = k.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        self.0 = z ^ (z >> 31);
    }
}

type PairMap = HashMap<u64, f32, std::hash::BuildHasherDefault<PairHasher>>;

/// Merge ratio for volumes whose contacts are necks: inside the empty band 0.55-0.95 of
/// grainbreak's dense phantom (seed 1: 0.70 and 0.75 both give 101 grains for 100, SA50 0.990;
/// 0.80 102, 0.85 104, 0.90 105).
pub const SADDLE_RATIO_NECKED: f64 = 0.75;
/// Merge ratio for volumes with flush contacts: a boundary whose saddle is within 2 % of the
/// smaller piece's maximum is a cut through a body. On gen2 base (848 grains) 0.97 merges more
/// contacts (740 grains, SA50 0.601), 0.99 keeps more cuts (834, SA50 0.563); 0.98 gives 786,
/// 0.589 (bench/segment/README-matrix.md).
pub const SADDLE_RATIO_FLUSH: f64 = 0.98;
/// Upper end of the contact range of saddle ratios and lower end of the band.
pub const SADDLE_BAND_LO: f64 = 0.55;
/// Upper end of the band: pairs above are cut bodies in either kind of packing.
pub const SADDLE_BAND_HI: f64 = 0.95;
/// Band-to-contact density ratios at which the chosen ratio leaves [`SADDLE_RATIO_NECKED`]
/// and reaches [`SADDLE_RATIO_FLUSH`] (linear between): every measured volume lies outside
/// (necked <= 0.43, flush >= 0.82), the ramp only decides volumes between the two.
pub const SADDLE_DENSITY_RAMP: (f64, f64) = (0.45, 0.8);
/// A band pair counts as evidence of a flush contact only when its saddle is at least this
/// far (distance-map units: voxels of the finest axis) below the smaller maximum: a cut through
/// a small grain's body differs by less, from the voxel steps of the distance map alone.
pub const SADDLE_MIN_DYNAMIC: f64 = 1.0;
/// Fewer contact pairs (ratio below [`SADDLE_BAND_LO`]) than this are too few to read the
/// packing from; the flush ratio is then used, which merges only cuts through a body (gen2's
/// sparse case has 14; at 0.75 it gives 523 grains for 563, at 0.98 564).
pub const SADDLE_MIN_CONTACTS: usize = 30;

/// The pieces of a label image and where they meet on the distance map: for each label its
/// largest distance, for each pair of labels touching across a voxel face the highest saddle
/// (the smaller distance of the two voxels of a face, maximised over their boundary).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SaddleGraph {
    /// `max_dist[l]`: the largest distance inside label `l` (index 0 unused).
    pub max_dist: Vec<f32>,
    /// `((a, b), saddle)` with `a < b`, sorted by pair.
    pub saddles: Vec<((u32, u32), f32)>,
}

/// How the saddle merge chose its ratio (written to `segment --json` as `saddle`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SaddleChoice {
    /// Pairs of touching pieces before the merge.
    pub pairs: usize,
    /// Pairs with ratio below [`SADDLE_BAND_LO`] (contacts).
    pub contact_pairs: usize,
    /// Pairs with ratio in [[`SADDLE_BAND_LO`], [`SADDLE_BAND_HI`]).
    pub band_pairs: usize,
    /// Band pairs whose saddle is at least [`SADDLE_MIN_DYNAMIC`] below the smaller maximum
    /// (the ones [`Self::band_density`] counts).
    pub band_pairs_resolved: usize,
    /// Resolved band pairs per unit ratio over contact pairs per unit ratio; `None` when the
    /// contacts were too few ([`SADDLE_MIN_CONTACTS`]).
    pub band_density: Option<f64>,
    /// The ratio the merge used.
    pub ratio: f64,
    /// The ratio was given, not chosen from the data.
    pub given: bool,
    /// Pieces merged.
    pub merged: usize,
}

impl SaddleGraph {
    /// The saddle ratio of every pair (saddle over the smaller of the two maxima) and its
    /// dynamic (the smaller maximum minus the saddle), in the order of [`Self::saddles`].
    pub fn ratios(&self) -> Vec<(f64, f64)> {
        self.saddles
            .iter()
            .map(|&((a, b), s)| {
                let (ma, mb) = (self.max_dist[a as usize], self.max_dist[b as usize]);
                (ratio(s, ma, mb), f64::from(ma.min(mb)) - f64::from(s))
            })
            .collect()
    }

    /// Merges pairs whose ratio reaches `min_ratio`, by decreasing ratio, with a merged group's
    /// maximum updated so that a chain of pieces merges step by step. Returns `map[l]`, the
    /// smallest label of the group `l` ends in (0 stays 0), and the number of merges.
    pub fn merge(&self, min_ratio: f64) -> Result<(Vec<u32>, usize)> {
        check_ratio(min_ratio)?;
        let n = self.max_dist.len().saturating_sub(1);
        let mut maxd = self.max_dist.clone();
        let mut pairs: Vec<(f64, u32, u32, f32)> = self
            .saddles
            .iter()
            .map(|&((a, b), s)| (ratio(s, maxd[a as usize], maxd[b as usize]), a, b, s))
            .filter(|p| p.0 >= min_ratio)
            .collect();
        // Decreasing ratio, ties by pair: the order does not depend on hash or thread order.
        pairs.sort_by(|x, y| y.0.total_cmp(&x.0).then((x.1, x.2).cmp(&(y.1, y.2))));
        let mut parent: Vec<u32> = (0..=n as u32).collect();
        let mut merges = 0;
        for (_, a, b, s) in pairs {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra == rb || ratio(s, maxd[ra as usize], maxd[rb as usize]) < min_ratio {
                continue;
            }
            // The workspace's union keeps the smaller root: the group's maximum goes there.
            union(&mut parent, ra, rb);
            let (keep, gone) = (ra.min(rb), ra.max(rb));
            maxd[keep as usize] = maxd[keep as usize].max(maxd[gone as usize]);
            merges += 1;
        }
        let map = (0..=n as u32).map(|l| find(&mut parent, l)).collect();
        Ok((map, merges))
    }

    /// The merge at `given`, or (with `None`) at the ratio [`choose_saddle_ratio`] reads from
    /// these pairs: the label map of [`Self::merge`] and what was chosen and merged. The one
    /// place both the in-memory and the chunked pipeline decide the merge.
    pub fn merge_choosing(&self, given: Option<f64>) -> Result<(Vec<u32>, SaddleChoice)> {
        let mut choice = choose_saddle_ratio(&self.ratios());
        if let Some(r) = given {
            choice.ratio = r;
            choice.given = true;
        }
        let (map, merged) = self.merge(choice.ratio)?;
        choice.merged = merged;
        Ok((map, choice))
    }
}

fn ratio(s: f32, ma: f32, mb: f32) -> f64 {
    let m = ma.min(mb);
    if m > 0.0 {
        f64::from(s) / f64::from(m)
    } else {
        0.0
    }
}

fn check_ratio(r: f64) -> Result<()> {
    if r.is_finite() && r > 0.0 && r <= 1.0 {
        Ok(())
    } else {
        Err(SegmentError::InvalidParameter {
            name: "merge_saddle",
            reason: format!("{r} must be in (0, 1]"),
        })
    }
}

/// The [`SaddleGraph`] of `labels` on the distance map `dist` (both C order, `shape`).
/// Slabs of z in parallel, their maxima and saddles combined by maximum, which does not
/// depend on the order: deterministic for any thread count.
pub fn saddle_graph(labels: &[u32], dist: &[f32], shape: Shape) -> Result<SaddleGraph> {
    check_shape(labels.len(), shape)?;
    check_shape(dist.len(), shape)?;
    let n = labels.par_iter().copied().max().unwrap_or(0) as usize;
    let [nz, ny, nx] = shape;
    let plane = ny * nx;
    type Found = (Vec<f32>, PairMap);
    // One accumulator per rayon split (a few per thread), not per slab: the per-label
    // maxima are n + 1 floats each, which per slab would be nz (n + 1) floats.
    let empty = || -> Found { (vec![0f32; n + 1], PairMap::default()) };
    let (max_dist, sad) = (0..nz)
        .into_par_iter()
        .fold(empty, |(mut maxd, mut sad), z| {
            let mut see = |a: u32, b: u32, s: f32| {
                let key = (u64::from(a.min(b)) << 32) | u64::from(a.max(b));
                let e = sad.entry(key).or_insert(0.0);
                *e = e.max(s);
            };
            for y in 0..ny {
                let row = z * plane + y * nx;
                let lr = &labels[row..row + nx];
                let dr = &dist[row..row + nx];
                // The next row and the next slice, where they exist.
                let ln = (y + 1 < ny).then(|| &labels[row + nx..row + 2 * nx]);
                let dn = (y + 1 < ny).then(|| &dist[row + nx..row + 2 * nx]);
                let lz = (z + 1 < nz).then(|| &labels[row + plane..row + plane + nx]);
                let dz = (z + 1 < nz).then(|| &dist[row + plane..row + plane + nx]);
                for x in 0..nx {
                    let a = lr[x];
                    if a == 0 {
                        continue;
                    }
                    let da = dr[x];
                    let m = &mut maxd[a as usize];
                    *m = m.max(da);
                    if x + 1 < nx && lr[x + 1] != a && lr[x + 1] != 0 {
                        see(a, lr[x + 1], da.min(dr[x + 1]));
                    }
                    if let (Some(l), Some(d)) = (ln, dn) {
                        if l[x] != a && l[x] != 0 {
                            see(a, l[x], da.min(d[x]));
                        }
                    }
                    if let (Some(l), Some(d)) = (lz, dz) {
                        if l[x] != a && l[x] != 0 {
                            see(a, l[x], da.min(d[x]));
                        }
                    }
                }
            }
            (maxd, sad)
        })
        .reduce(empty, |(mut ma, mut sa), (mb, sb)| {
            for (a, b) in ma.iter_mut().zip(mb) {
                *a = a.max(b);
            }
            for (k, v) in sb {
                let e = sa.entry(k).or_insert(0.0);
                *e = e.max(v);
            }
            (ma, sa)
        });
    let mut saddles: Vec<((u32, u32), f32)> = sad
        .into_iter()
        .map(|(k, v)| (((k >> 32) as u32, k as u32), v))
        .collect();
    saddles.sort_unstable_by_key(|p| p.0);
    Ok(SaddleGraph { max_dist, saddles })
}

/// The merge ratio for a volume whose touching pieces have these `(ratio, dynamic)` pairs
/// ([`SaddleGraph::ratios`]; see the module documentation): the density per unit ratio of the
/// pairs in the band [0.55, 0.95) with a dynamic of at least [`SADDLE_MIN_DYNAMIC`], over the
/// density of all pairs below 0.55, `q`, gives [`SADDLE_RATIO_NECKED`] for `q <= 0.45`,
/// [`SADDLE_RATIO_FLUSH`] for `q >= 0.8` and a linear ramp between. With fewer than
/// [`SADDLE_MIN_CONTACTS`] pairs below 0.55, the flush ratio (merge only cut bodies). NaN
/// ratios are not counted.
pub fn choose_saddle_ratio(pairs: &[(f64, f64)]) -> SaddleChoice {
    let contact = pairs.iter().filter(|p| p.0 < SADDLE_BAND_LO).count();
    let in_band = |p: &&(f64, f64)| (SADDLE_BAND_LO..SADDLE_BAND_HI).contains(&p.0);
    let band = pairs.iter().filter(in_band).count();
    let resolved = pairs
        .iter()
        .filter(in_band)
        .filter(|p| p.1 >= SADDLE_MIN_DYNAMIC)
        .count();
    let band_density = (contact >= SADDLE_MIN_CONTACTS).then(|| {
        (resolved as f64 / (SADDLE_BAND_HI - SADDLE_BAND_LO)) / (contact as f64 / SADDLE_BAND_LO)
    });
    let ratio = match band_density {
        None => SADDLE_RATIO_FLUSH,
        Some(q) => {
            let (q0, q1) = SADDLE_DENSITY_RAMP;
            let t = ((q - q0) / (q1 - q0)).clamp(0.0, 1.0);
            SADDLE_RATIO_NECKED + t * (SADDLE_RATIO_FLUSH - SADDLE_RATIO_NECKED)
        }
    };
    SaddleChoice {
        pairs: pairs.len(),
        contact_pairs: contact,
        band_pairs: band,
        band_pairs_resolved: resolved,
        band_density,
        ratio,
        given: false,
        merged: 0,
    }
}

/// The saddle merge on a label image: builds its [`SaddleGraph`] on `dist` (the solid's
/// distance map, not negated), uses `ratio` or (with `None`) [`choose_saddle_ratio`], merges
/// and renumbers the labels 1..n in their order. Returns what was chosen and merged.
pub fn merge_saddle_auto(
    labels: &mut [u32],
    dist: &[f32],
    shape: Shape,
    ratio: Option<f64>,
) -> Result<SaddleChoice> {
    if let Some(r) = ratio {
        check_ratio(r)?;
    }
    let (map, choice) = saddle_graph(labels, dist, shape)?.merge_choosing(ratio)?;
    if choice.merged > 0 {
        labels.par_iter_mut().for_each(|l| *l = map[*l as usize]);
        crate::label::relabel_sequential(labels);
    }
    Ok(choice)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(ratio, dynamic)` pairs with dynamic 2 (resolved) unless given.
    fn pairs(r: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
        r.map(|r| (r, 2.0)).collect()
    }

    #[test]
    fn necked_and_flush_histograms_get_their_ratios() {
        // Necked: 180 contacts spread over 0-0.55, 10 pairs in the band, 60 cuts near 1.
        let mut r = pairs((0..180).map(|i| 0.05 + 0.5 * i as f64 / 180.0));
        r.extend(pairs((0..10).map(|i| 0.6 + 0.03 * i as f64)));
        r.extend(pairs((0..60).map(|i| 0.95 + 0.05 * i as f64 / 60.0)));
        let c = choose_saddle_ratio(&r);
        assert_eq!((c.contact_pairs, c.band_pairs, c.pairs), (180, 10, 250));
        // q = (10 / 0.4) / (180 / 0.55) = 0.0764.
        assert!((c.band_density.unwrap() - 25.0 / (180.0 / 0.55)).abs() < 1e-12);
        assert_eq!(c.ratio, SADDLE_RATIO_NECKED);
        // Flush: uniform ratios over 0-1 give q = 1: the flush ratio.
        let r = pairs((0..1000).map(|i| (i as f64 + 0.5) / 1000.0));
        let c = choose_saddle_ratio(&r);
        assert!((c.band_density.unwrap() - 1.0).abs() < 1e-9);
        assert!((c.ratio - SADDLE_RATIO_FLUSH).abs() < 1e-9);
        // The same band of unresolved pairs (dynamic below one voxel) counts for nothing.
        let r: Vec<(f64, f64)> = r.iter().map(|&(q, _)| (q, 0.5)).collect();
        let c = choose_saddle_ratio(&r);
        assert_eq!((c.band_pairs, c.band_pairs_resolved), (400, 0));
        assert_eq!((c.band_density, c.ratio), (Some(0.0), SADDLE_RATIO_NECKED));
        // Half way up the ramp, q = 0.625: the middle of the two ratios.
        let mut r = pairs((0..400).map(|i| 0.55 * (i as f64 + 0.5) / 400.0));
        r.extend(pairs(
            (0..182).map(|i| 0.55 + 0.4 * (i as f64 + 0.5) / 182.0),
        ));
        let c = choose_saddle_ratio(&r);
        let q = (182.0 / 0.4) / (400.0 / 0.55);
        assert!((c.band_density.unwrap() - q).abs() < 1e-12);
        let (q0, q1) = SADDLE_DENSITY_RAMP;
        let want =
            SADDLE_RATIO_NECKED + (q - q0) / (q1 - q0) * (SADDLE_RATIO_FLUSH - SADDLE_RATIO_NECKED);
        assert!((c.ratio - want).abs() < 1e-12);
        assert!(c.ratio > SADDLE_RATIO_NECKED + 0.1 && c.ratio < SADDLE_RATIO_FLUSH - 0.1);
        // Too few contacts (29 below 0.55), however empty the band: the flush ratio.
        let mut r = pairs((0..29).map(|i| 0.01 * i as f64));
        r.extend(pairs((0..500).map(|_| 0.99)));
        let c = choose_saddle_ratio(&r);
        assert_eq!((c.band_density, c.ratio), (None, SADDLE_RATIO_FLUSH));
        r.push((0.3, 2.0));
        assert_eq!(choose_saddle_ratio(&r).ratio, SADDLE_RATIO_NECKED);
    }

    /// Three pieces in a row: 1-2 cut through a body (saddle 9.9 of maxima 10 and 10), 2-3 a
    /// neck (saddle 3 of 10 and 8).
    fn chain() -> SaddleGraph {
        SaddleGraph {
            max_dist: vec![0.0, 10.0, 10.0, 8.0],
            saddles: vec![((1, 2), 9.9), ((2, 3), 3.0)],
        }
    }

    #[test]
    fn merge_joins_cuts_only_and_keeps_the_smallest_label() {
        let g = chain();
        let r = g.ratios();
        assert!((r[0].0 - 0.99).abs() < 1e-6 && (r[1].0 - 0.375).abs() < 1e-6);
        assert!((r[0].1 - 0.1).abs() < 1e-5 && (r[1].1 - 5.0).abs() < 1e-6);
        let (map, k) = g.merge(0.98).unwrap();
        assert_eq!((map, k), (vec![0, 1, 1, 3], 1));
        let (map, k) = g.merge(0.3).unwrap();
        assert_eq!((map, k), (vec![0, 1, 1, 1], 2));
        assert!(g.merge(0.0).is_err() && g.merge(1.5).is_err() && g.merge(f64::NAN).is_err());
    }

    #[test]
    fn graph_of_a_label_image() {
        // One row: labels 1 1 2 2 0 3 with distances 1 2 3 1 0 5; pairs: (1, 2) saddle
        // min(2, 3) = 2; 3 touches nobody.
        let labels = [1, 1, 2, 2, 0, 3];
        let dist = [1.0, 2.0, 3.0, 1.0, 0.0, 5.0];
        let g = saddle_graph(&labels, &dist, [1, 1, 6]).unwrap();
        assert_eq!(g.max_dist, vec![0.0, 2.0, 3.0, 5.0]);
        assert_eq!(g.saddles, vec![((1, 2), 2.0)]);
        let mut l = labels;
        let c = merge_saddle_auto(&mut l, &dist, [1, 1, 6], Some(0.9)).unwrap();
        // ratio 2 / min(2, 3) = 1: merged, renumbered 1 1 1 1 0 2.
        assert_eq!((c.merged, c.given, c.ratio), (1, true, 0.9));
        assert_eq!(l, [1, 1, 1, 1, 0, 2]);
        assert!(merge_saddle_auto(&mut l, &dist, [1, 2, 6], None).is_err());
    }
}
