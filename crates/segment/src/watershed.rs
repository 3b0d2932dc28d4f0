//! Marker-controlled watershed by priority flooding.
//!
//! Algorithm: Meyer's flooding (F. Meyer, "Topographic distance and watershed lines", Signal
//! Processing 38, 1994) with a priority queue ordered by (grey value, insertion age), exactly
//! as `skimage.segmentation.watershed`: the oldest entry wins among equal values, which
//! floods plateaus breadth-first from their borders and makes the result deterministic and
//! independent of the thread count (the flood itself is sequential; it is O(N log F) with F
//! the front size, small next to N). Optional compactness (Neubert & Protzel 2014) adds
//! `compactness * distance to the seed voxel` to the priority, giving rounder regions.

use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, unravel, Connectivity, KeySet, Neighbours, Shape};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

#[inline]
fn f64_key(v: f64) -> u64 {
    let b = v.to_bits();
    if b & 0x8000_0000_0000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000_0000_0000
    }
}

/// Options of [`watershed_in_place`].
#[derive(Clone, Copy, Debug)]
pub struct WatershedOptions {
    /// Neighbourhood of the flood (spam uses 26, scikit-image's default is 6).
    pub connectivity: Connectivity,
    /// 0 for the classic watershed; > 0 for compact watershed.
    pub compactness: f64,
    /// Relative voxel spacing for the compactness distance (spacing / finest spacing).
    pub rel_spacing: [f64; 3],
}

impl Default for WatershedOptions {
    fn default() -> Self {
        Self {
            connectivity: Connectivity::TwentySix,
            compactness: 0.0,
            rel_spacing: [1.0; 3],
        }
    }
}

/// Floods `image` (lowest first; pass the negated distance map to grow grains from their
/// centres) from the seeds in `labels` (non-zero = seed label), writing the result into
/// `labels` in place (no second label volume: 4 bytes per voxel in total). Voxels outside
/// `mask` stay 0, as do masked voxels that no seed can reach. Seeds outside the mask are
/// cleared. Returns the number of voxels labelled by the flood.
///
/// # Examples
///
/// A row of 9 voxels with two valleys (x = 1 and x = 7) and a ridge at x = 5: flooding from
/// a seed in each valley splits the row at the ridge, which goes to the basin that reaches
/// it first (the left one, at the lower level 3 against 4).
///
/// ```
/// use grainbreak_segment::watershed::{watershed_in_place, WatershedOptions};
/// let image = [2.0f32, 0.0, 1.0, 2.0, 3.0, 5.0, 4.0, 0.5, 1.0];
/// let mut labels = [0u32, 1, 0, 0, 0, 0, 0, 2, 0];
/// let n = watershed_in_place(&image, &mut labels, None, [1, 1, 9], WatershedOptions::default())
///     .unwrap();
/// assert_eq!(n, 7);
/// assert_eq!(labels, [1, 1, 1, 1, 1, 1, 2, 2, 2]);
/// ```
pub fn watershed_in_place(
    image: &[f32],
    labels: &mut [u32],
    mask: Option<&[bool]>,
    shape: Shape,
    opts: WatershedOptions,
) -> Result<usize> {
    let n = check_shape(image.len(), shape)?;
    check_shape(labels.len(), shape)?;
    if let Some(m) = mask {
        check_shape(m.len(), shape)?;
    }
    if !(opts.compactness.is_finite() && opts.compactness >= 0.0) {
        return Err(SegmentError::InvalidParameter {
            name: "compactness",
            reason: format!("{} must be finite and >= 0", opts.compactness),
        });
    }
    let inside = |i: usize| mask.is_none_or(|m| m[i]);
    let nb = Neighbours::new(shape, opts.connectivity);
    let compact = opts.compactness > 0.0;
    if !compact && n < u32::MAX as usize {
        if let Some(levels) = distinct_levels(image, mask)? {
            return Ok(flood_buckets(image, labels, mask, shape, &nb, &levels));
        }
    }
    // Entry: (priority key << 64 | age, voxel, seed voxel).
    let mut heap: BinaryHeap<Reverse<(u128, u64, u64)>> = BinaryHeap::new();
    let mut age: u64 = 0;
    for i in 0..n {
        if labels[i] != 0 {
            if !inside(i) {
                labels[i] = 0;
                continue;
            }
            let v = image[i] as f64;
            if !v.is_finite() {
                return Err(SegmentError::NonFinite { index: i, value: v });
            }
            heap.push(Reverse((
                ((f64_key(v) as u128) << 64) | age as u128,
                i as u64,
                i as u64,
            )));
            age += 1;
        }
    }
    let mut flooded = 0usize;
    while let Some(Reverse((_, iu, src))) = heap.pop() {
        let i = iu as usize;
        let lab = if compact {
            // Compact mode labels at pop time: a voxel may be queued by several seeds and the
            // cheapest (value + compactness * distance) claims it.
            if labels[i] != 0 && iu != src {
                continue;
            }
            if iu != src {
                labels[i] = labels[src as usize];
                flooded += 1;
            }
            labels[i]
        } else {
            labels[i]
        };
        let (z, y, x) = unravel(i, shape);
        let (sz, sy, sx) = if compact {
            unravel(src as usize, shape)
        } else {
            (0, 0, 0)
        };
        let mut err = None;
        nb.for_each(i, z, y, x, |j| {
            if labels[j] != 0 || !inside(j) {
                return;
            }
            let mut v = image[j] as f64;
            if !v.is_finite() {
                err = Some(SegmentError::NonFinite { index: j, value: v });
                return;
            }
            if compact {
                let (jz, jy, jx) = unravel(j, shape);
                let d = ((jz as f64 - sz as f64) * opts.rel_spacing[0]).powi(2)
                    + ((jy as f64 - sy as f64) * opts.rel_spacing[1]).powi(2)
                    + ((jx as f64 - sx as f64) * opts.rel_spacing[2]).powi(2);
                v += opts.compactness * d.sqrt();
            } else {
                labels[j] = lab;
                flooded += 1;
            }
            heap.push(Reverse((
                ((f64_key(v) as u128) << 64) | age as u128,
                j as u64,
                src,
            )));
            age += 1;
        });
        if let Some(e) = err {
            return Err(e);
        }
    }
    Ok(flooded)
}

/// Most distinct grey levels for which the bucket queue is used (a distance map of
/// isotropic voxels has only as many levels as distinct squared integer distances).
const MAX_LEVELS: usize = 1 << 20;

/// Rank of a key among the sorted distinct levels, through a table on the key's top 16 bits
/// (sign, exponent and 7 mantissa bits of the f32), so a lookup is a short search inside one
/// table cell instead of a full binary search: the rank is needed for every voxel.
struct LevelIndex<'a> {
    levels: &'a [u32],
    start: Vec<u32>,
}

impl<'a> LevelIndex<'a> {
    fn new(levels: &'a [u32]) -> Self {
        let mut start = vec![0u32; (1 << 16) + 1];
        let mut k = 0usize;
        for (hi, s) in start.iter_mut().enumerate() {
            while k < levels.len() && ((levels[k] >> 16) as usize) < hi {
                k += 1;
            }
            *s = k as u32;
        }
        Self { levels, start }
    }

    /// Index of `key` in the levels (or of the next larger level, clamped to the last).
    #[inline]
    fn rank(&self, key: u32) -> usize {
        let hi = (key >> 16) as usize;
        let (a, b) = (self.start[hi] as usize, self.start[hi + 1] as usize);
        let r = a + self.levels[a..b].partition_point(|&l| l < key);
        r.min(self.levels.len() - 1)
    }
}

/// Sorted order-preserving keys of the distinct values inside the mask, or `None` when there
/// are more than [`MAX_LEVELS`]. Fails on non-finite values.
fn distinct_levels(image: &[f32], mask: Option<&[bool]>) -> Result<Option<Vec<u32>>> {
    use rayon::prelude::*;
    if let Some(i) = crate::grey::first_where(image, |v| !v.is_finite()) {
        return Err(SegmentError::NonFinite {
            index: i,
            value: image[i] as f64,
        });
    }
    let set = image
        .par_chunks(1 << 16)
        .enumerate()
        .try_fold(KeySet::default, |mut s, (k, c)| {
            let base = k << 16;
            // A direct-mapped cache of keys already in the set: a distance map has a few
            // hundred levels, so almost every voxel is answered here without hashing (the
            // level scan of gen2 base, one thread: 16 ms with a hash insert at every change
            // of value, 5-13 ms with the cache). u32::MAX is no finite value's key, so it
            // marks an empty slot.
            let mut seen = [u32::MAX; 1024];
            for (o, &v) in c.iter().enumerate() {
                if mask.is_some_and(|m| !m[base + o]) {
                    continue;
                }
                let key = crate::markers::f32_key(v);
                let slot = ((key ^ (key >> 10) ^ (key >> 20)) & 1023) as usize;
                if seen[slot] != key {
                    s.insert(key);
                    seen[slot] = key;
                }
            }
            if s.len() > MAX_LEVELS {
                None
            } else {
                Some(s)
            }
        })
        .try_reduce(KeySet::default, |mut a, b| {
            a.extend(b);
            if a.len() > MAX_LEVELS {
                None
            } else {
                Some(a)
            }
        });
    Ok(set.map(|s| {
        let mut v: Vec<u32> = s.into_iter().collect();
        v.sort_unstable();
        v
    }))
}

/// The same flood as the heap, with one FIFO queue per grey level (a hierarchical queue,
/// Meyer 1991; Beucher & Meyer 1993). Popping the lowest non-empty level and FIFO order inside
/// a level is exactly the heap's (value, age) order, including for entries pushed below the
/// current level, so the result is identical; it costs O(1) per voxel instead of O(log F).
///
/// The flood is bound by memory latency (each popped voxel reads 26 neighbours spread over 9
/// rows of 3 planes, and a level's front spans the whole volume), so three things keep the
/// traffic down, none of which changes the result:
/// - the label array carries everything the flood reads: outside-mask voxels hold `OUT`, and
///   unlabelled voxels hold `FREE | face flag | level rank`, precomputed in parallel, so a neighbour costs
///   one read of one array (no grey value, no mask, no binary search in the loop);
/// - a flag for voxels on a face of the volume, set in the parallel pass and carried by the
///   queue entries, so interior voxels (almost all) need no coordinate division and no bounds
///   checks in the sequential loop;
/// - the neighbourhood rows of the entry `PREFETCH_AHEAD` places down the current queue are
///   prefetched, so several cache misses are in flight at once.
///
/// Falls back to [`flood_buckets_plain`] when labels or indices do not fit the encoding
/// (seed labels >= 2^31, or >= 2^31 voxels).
fn flood_buckets(
    image: &[f32],
    labels: &mut [u32],
    mask: Option<&[bool]>,
    shape: Shape,
    nb: &Neighbours,
    levels: &[u32],
) -> usize {
    use rayon::prelude::*;
    use std::collections::VecDeque;
    const FREE: u32 = 1 << 31;
    const OUT: u32 = u32::MAX;
    // In a free voxel's code: the voxel lies on a face of the volume (ranks use bits 0..20).
    const FREE_EDGE: u32 = 1 << 30;
    // In a queue entry: the same flag, next to a voxel index < 2^31.
    const EDGE: u32 = 1 << 31;
    const PREFETCH_AHEAD: usize = 8;
    let n = labels.len();
    if n >= (1usize << 31) || crate::grey::first_where(labels, |&l| l >= FREE).is_some() {
        return flood_buckets_plain(image, labels, mask, shape, nb, levels);
    }
    let index = LevelIndex::new(levels);
    let rank = |v: f32| index.rank(crate::markers::f32_key(v)) as u32;
    let [nz, ny, nx] = shape;
    let plane = ny * nx;
    let on_edge = |i: usize| {
        let (z, y, x) = unravel(i, shape);
        z == 0 || y == 0 || x == 0 || z + 1 == nz || y + 1 == ny || x + 1 == nx
    };
    // Seeds first (raster order, as the heap's ages), then encode the free voxels.
    let mut buckets: Vec<VecDeque<u32>> =
        (0..levels.len().max(1)).map(|_| VecDeque::new()).collect();
    let mut cur = usize::MAX;
    for i in 0..n {
        let l = labels[i];
        if l != 0 {
            if mask.is_some_and(|m| !m[i]) {
                continue; // cleared below
            }
            let r = rank(image[i]) as usize;
            buckets[r].push_back(i as u32 | if on_edge(i) { EDGE } else { 0 });
            cur = cur.min(r);
        }
    }
    // Row by row, so the face flag needs no coordinate division per voxel.
    labels
        .par_chunks_mut(nx)
        .enumerate()
        .with_min_len(64)
        .for_each(|(row, ls)| {
            let (z, y) = (row / ny, row % ny);
            let edge_row = z == 0 || y == 0 || z + 1 == nz || y + 1 == ny;
            let base = row * nx;
            for (x, l) in ls.iter_mut().enumerate() {
                let i = base + x;
                if mask.is_some_and(|m| !m[i]) {
                    *l = OUT;
                } else if *l == 0 {
                    let edge = edge_row || x == 0 || x + 1 == nx;
                    *l = FREE | rank(image[i]) | if edge { FREE_EDGE } else { 0 };
                }
            }
        });
    let restore = |labels: &mut [u32]| {
        labels.par_iter_mut().for_each(|l| {
            if *l >= FREE {
                *l = 0;
            }
        });
    };
    if cur == usize::MAX {
        restore(labels);
        return 0;
    }
    let flat: Vec<isize> = nb
        .offsets()
        .iter()
        .map(|o| o[0] * plane as isize + o[1] * nx as isize + o[2])
        .collect();
    // One prefetch per neighbourhood row: the leftmost neighbour of each (dz, dy).
    let mut rows: Vec<isize> = Vec::new();
    for o in nb.offsets().iter().chain(std::iter::once(&[0, 0, 0])) {
        let start = o[0] * plane as isize + o[1] * nx as isize - 1;
        if !rows.contains(&start) {
            rows.push(start);
        }
    }
    let mut flooded = 0usize;
    loop {
        while cur < buckets.len() && buckets[cur].is_empty() {
            // A drained level gives its memory back: every level's queue once held a whole
            // shell of the front, and keeping all those capacities would add up to about
            // 8 bytes per solid voxel. A level refilled later simply grows again.
            if buckets[cur].capacity() > 1024 {
                buckets[cur] = VecDeque::new();
            }
            cur += 1;
        }
        if cur >= buckets.len() {
            break;
        }
        let q = &mut buckets[cur];
        let e = q.pop_front().unwrap();
        if let Some(&ahead) = q.get(PREFETCH_AHEAD) {
            let j = (ahead & !EDGE) as isize;
            let base = labels.as_ptr();
            for &r in &rows {
                prefetch(base.wrapping_offset(j + r));
            }
        }
        let i = (e & !EDGE) as usize;
        let lab = labels[i];
        let mut lowest = cur;
        let mut visit = |j: usize, labels: &mut [u32]| {
            let v = labels[j];
            if v < FREE || v == OUT {
                return;
            }
            labels[j] = lab;
            flooded += 1;
            let r = (v & (FREE_EDGE - 1)) as usize;
            buckets[r].push_back(j as u32 | if v & FREE_EDGE != 0 { EDGE } else { 0 });
            lowest = lowest.min(r);
        };
        if e & EDGE == 0 {
            for &d in &flat {
                visit((i as isize + d) as usize, labels);
            }
        } else {
            let (z, y, x) = unravel(i, shape);
            nb.for_each(i, z, y, x, |j| visit(j, labels));
        }
        cur = lowest;
    }
    restore(labels);
    flooded
}

/// Prefetches the cache line holding `p` (a hint: never faults, even out of bounds).
#[inline(always)]
fn prefetch(p: *const u32) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetch is a hint that never dereferences or faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch(p as *const i8, std::arch::x86_64::_MM_HINT_T0);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// The bucket flood without the label encoding (for seed labels >= 2^31 or >= 2^31 voxels):
/// outside-mask voxels carry a sentinel, ranks are looked up per push.
fn flood_buckets_plain(
    image: &[f32],
    labels: &mut [u32],
    mask: Option<&[bool]>,
    shape: Shape,
    nb: &Neighbours,
    levels: &[u32],
) -> usize {
    use rayon::prelude::*;
    use std::collections::VecDeque;
    let rank = |v: f32| {
        levels
            .binary_search(&crate::markers::f32_key(v))
            .unwrap_or_else(|e| e.min(levels.len() - 1))
    };
    const OUT: u32 = u32::MAX;
    if let Some(m) = mask {
        labels
            .par_iter_mut()
            .zip(m.par_iter())
            .for_each(|(l, &inside)| {
                if !inside {
                    *l = OUT;
                }
            });
    }
    let mut buckets: Vec<VecDeque<usize>> =
        (0..levels.len().max(1)).map(|_| VecDeque::new()).collect();
    let mut cur = usize::MAX;
    for i in 0..labels.len() {
        let l = labels[i];
        if l != 0 && l != OUT {
            let r = rank(image[i]);
            buckets[r].push_back(i);
            cur = cur.min(r);
        }
    }
    let mut flooded = 0usize;
    if cur != usize::MAX {
        loop {
            while cur < buckets.len() && buckets[cur].is_empty() {
                cur += 1;
            }
            if cur >= buckets.len() {
                break;
            }
            let i = buckets[cur].pop_front().unwrap();
            let lab = labels[i];
            let (z, y, x) = unravel(i, shape);
            let mut lowest = cur;
            nb.for_each(i, z, y, x, |j| {
                if labels[j] != 0 {
                    return;
                }
                labels[j] = lab;
                flooded += 1;
                let r = rank(image[j]);
                buckets[r].push_back(j);
                lowest = lowest.min(r);
            });
            cur = lowest;
        }
    }
    if mask.is_some() {
        labels.par_iter_mut().for_each(|l| {
            if *l == OUT {
                *l = 0;
            }
        });
    }
    flooded
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edt::distance_transform_edt;
    use crate::markers::{h_maxima, label_markers};

    #[test]
    fn two_overlapping_spheres_split_at_the_neck() {
        // Spheres of radius 8 centred 12 voxels apart along x: the neck is the plane x = 16.
        let shape = [21, 21, 37];
        let (c1, c2) = ([10.0, 10.0, 10.0], [10.0, 10.0, 22.0]);
        let mut mask = vec![false; 21 * 21 * 37];
        for z in 0..21 {
            for y in 0..21 {
                for x in 0..37 {
                    let p = [z as f64, y as f64, x as f64];
                    let d = |c: [f64; 3]| {
                        ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2))
                            .sqrt()
                    };
                    mask[(z * 21 + y) * 37 + x] = d(c1) <= 8.0 || d(c2) <= 8.0;
                }
            }
        }
        let dist = distance_transform_edt(&mask, shape, [1.0; 3]).unwrap();
        let mk = h_maxima(&dist, Some(&mask), shape, 1.0, Connectivity::TwentySix).unwrap();
        let (mut lab, nm) = label_markers(&mk, shape, Connectivity::TwentySix).unwrap();
        assert_eq!(nm, 2);
        let neg: Vec<f32> = dist.iter().map(|d| -d).collect();
        watershed_in_place(
            &neg,
            &mut lab,
            Some(&mask),
            shape,
            WatershedOptions::default(),
        )
        .unwrap();
        let mut wrong = 0;
        let mut total = 0;
        for z in 0..21 {
            for y in 0..21 {
                for x in 0..37 {
                    let i = (z * 21 + y) * 37 + x;
                    if !mask[i] {
                        assert_eq!(lab[i], 0);
                        continue;
                    }
                    assert_ne!(lab[i], 0);
                    total += 1;
                    let want = if x < 16 {
                        lab[(10 * 21 + 10) * 37 + 10]
                    } else if x > 16 {
                        lab[(10 * 21 + 10) * 37 + 22]
                    } else {
                        lab[i]
                    };
                    if lab[i] != want {
                        wrong += 1;
                    }
                }
            }
        }
        assert_ne!(lab[(10 * 21 + 10) * 37 + 10], lab[(10 * 21 + 10) * 37 + 22]);
        assert_eq!(
            wrong, 0,
            "{wrong} of {total} voxels on the wrong side of the neck"
        );
    }

    #[test]
    fn bucket_queue_equals_heap_on_random_images() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..20 {
            let shape = [
                rng.random_range(1..6),
                rng.random_range(1..9),
                rng.random_range(1..9),
            ];
            let n: usize = shape.iter().product();
            let img: Vec<f32> = (0..n)
                .map(|_| rng.random_range(0..6) as f32 - 2.5)
                .collect();
            let mask: Vec<bool> = (0..n).map(|_| rng.random_bool(0.8)).collect();
            let mut seeds = vec![0u32; n];
            for k in 0..rng.random_range(1..5u32) {
                seeds[rng.random_range(0..n)] = k + 1;
            }
            for conn in [Connectivity::Six, Connectivity::TwentySix] {
                let nb = Neighbours::new(shape, conn);
                let mut a = seeds.clone();
                let levels = distinct_levels(&img, Some(&mask)).unwrap().unwrap();
                flood_buckets(&img, &mut a, Some(&mask), shape, &nb, &levels);
                // Heap path: compactness 0 but forced through the heap by a huge level count is
                // not possible here, so run the heap loop via a tiny compactness of exactly 0
                // on a copy with the bucket path disabled.
                let mut b = seeds.clone();
                heap_flood_for_test(&img, &mut b, Some(&mask), shape, conn);
                assert_eq!(a, b, "{shape:?} {conn:?}");
            }
        }
    }

    #[test]
    fn encoded_and_plain_bucket_floods_equal_the_heap_in_the_interior_too() {
        // Volumes big enough that most voxels take the interior fast path; the plain fallback
        // is forced by a seed label >= 2^31.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for round in 0..6 {
            let shape = [
                rng.random_range(6..14),
                rng.random_range(6..16),
                rng.random_range(6..18),
            ];
            let n: usize = shape.iter().product();
            let img: Vec<f32> = (0..n)
                .map(|_| rng.random_range(0..40) as f32 * 0.25)
                .collect();
            let mask: Vec<bool> = (0..n).map(|_| rng.random_bool(0.9)).collect();
            let mut seeds = vec![0u32; n];
            let big = round % 2 == 1;
            for k in 0..rng.random_range(2..9u32) {
                seeds[rng.random_range(0..n)] = if big { (1 << 31) + k } else { k + 1 };
            }
            for conn in [
                Connectivity::Six,
                Connectivity::Eighteen,
                Connectivity::TwentySix,
            ] {
                let nb = Neighbours::new(shape, conn);
                let levels = distinct_levels(&img, Some(&mask)).unwrap().unwrap();
                let mut a = seeds.clone();
                flood_buckets(&img, &mut a, Some(&mask), shape, &nb, &levels);
                let mut b = seeds.clone();
                heap_flood_for_test(&img, &mut b, Some(&mask), shape, conn);
                assert_eq!(a, b, "{shape:?} {conn:?} big labels {big}");
                assert!(a.iter().zip(&mask).all(|(&l, &m)| m || l == 0));
            }
        }
    }

    #[test]
    fn level_index_ranks_like_a_binary_search() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut vals: Vec<f32> = (0..3000)
            .map(|_| match rng.random_range(0..3) {
                0 => -(rng.random_range(0..2000) as f32).sqrt(),
                1 => rng.random_range(-1e6f32..1e6),
                _ => rng.random_range(-1.0f32..1.0) * 1e-30,
            })
            .collect();
        vals.push(0.0);
        let mut levels: Vec<u32> = vals.iter().map(|&v| crate::markers::f32_key(v)).collect();
        levels.sort_unstable();
        levels.dedup();
        let idx = LevelIndex::new(&levels);
        for &v in &vals {
            let k = crate::markers::f32_key(v);
            assert_eq!(idx.rank(k), levels.binary_search(&k).unwrap());
        }
        assert_eq!(idx.rank(u32::MAX), levels.len() - 1);
        assert_eq!(idx.rank(0), 0);
    }

    /// The heap flood of `watershed_in_place` without the bucket shortcut.
    fn heap_flood_for_test(
        image: &[f32],
        labels: &mut [u32],
        mask: Option<&[bool]>,
        shape: Shape,
        conn: Connectivity,
    ) {
        let nb = Neighbours::new(shape, conn);
        let inside = |i: usize| mask.is_none_or(|m| m[i]);
        let mut heap: BinaryHeap<Reverse<(u128, u64)>> = BinaryHeap::new();
        let mut age = 0u64;
        for i in 0..labels.len() {
            if labels[i] != 0 {
                if !inside(i) {
                    labels[i] = 0;
                    continue;
                }
                heap.push(Reverse((
                    ((f64_key(image[i] as f64) as u128) << 64) | age as u128,
                    i as u64,
                )));
                age += 1;
            }
        }
        while let Some(Reverse((_, i))) = heap.pop() {
            let i = i as usize;
            let (z, y, x) = unravel(i, shape);
            let lab = labels[i];
            nb.for_each(i, z, y, x, |j| {
                if labels[j] != 0 || !inside(j) {
                    return;
                }
                labels[j] = lab;
                heap.push(Reverse((
                    ((f64_key(image[j] as f64) as u128) << 64) | age as u128,
                    j as u64,
                )));
                age += 1;
            });
        }
    }

    #[test]
    fn plateau_is_split_halfway_and_unreached_stays_zero() {
        // Flat line between two seeds: FIFO tie-breaking splits it in the middle.
        let img = vec![0f32; 10];
        let mut lab = vec![0u32; 10];
        lab[0] = 1;
        lab[7] = 2;
        let mut mask = vec![true; 10];
        mask[8] = false;
        watershed_in_place(
            &img,
            &mut lab,
            Some(&mask),
            [1, 1, 10],
            WatershedOptions::default(),
        )
        .unwrap();
        assert_eq!(lab, vec![1, 1, 1, 1, 2, 2, 2, 2, 0, 0]);
    }

    #[test]
    fn compactness_moves_the_boundary_towards_the_middle() {
        // Ramp descending to the right: classic watershed lets seed 2 (right, low) take less
        // than compact watershed does not... check that compact gives the geometric midpoint.
        let img: Vec<f32> = (0..21).map(|x| -(x as f32) * 0.01).collect();
        let mut a = vec![0u32; 21];
        a[0] = 1;
        a[20] = 2;
        let mut b = a.clone();
        watershed_in_place(&img, &mut a, None, [1, 1, 21], WatershedOptions::default()).unwrap();
        // Classic: flooding from the low seed 2 proceeds first and takes everything down to x = 1.
        assert_eq!(a.iter().filter(|&&l| l == 1).count(), 1);
        let o = WatershedOptions {
            compactness: 1.0,
            ..Default::default()
        };
        watershed_in_place(&img, &mut b, None, [1, 1, 21], o).unwrap();
        let n1 = b.iter().filter(|&&l| l == 1).count();
        assert!((10..=11).contains(&n1), "{b:?}");
    }
}
