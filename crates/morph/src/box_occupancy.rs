//! Occupancy of grid boxes of any size, for [`crate::box_count`].
//!
//! The object (or its outline) is packed into bits, one row of 64-bit words per (z, y) line of
//! the counting region. Whether a box holds an object voxel ("any") and whether it is all
//! object ("all") are both separable reductions: OR (and AND) the rows of each box row along
//! y, 64 voxels per operation, then the box rows of each box layer along z, and test each
//! box's x run on the reduced words with one or two masked compares. A size s with one grid
//! offset costs about N/64 + N/(64 s) word operations plus a few per box (N/s³), instead of a
//! pass over all N voxels as a byte mask would: PoreSpy's ladder of large boxes (10 to 128
//! voxels) and small ones alike become cheap, and the packed mask (N/8 bytes) stays in cache.
//! Several grid offsets reuse the y reduction for every z and x offset, and the z reduction
//! for every x offset.
//!
//! Voxels outside the region are background, so a box reaching past the region is never "all
//! object" (PoreSpy's boundary count; the region padded by background). Everything is
//! integer and bit arithmetic: the counts do not depend on the number of threads.

use rayon::prelude::*;

/// What a box must contain to be counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum CountMode {
    /// At least one object voxel (the paper's reading; Moisy's boxcount.m).
    Mass,
    /// At least one object and one background voxel (PoreSpy's boxcount).
    Boundary,
    /// At least one outline voxel: object voxels with a 6-neighbour in the background
    /// (BoneJ counts the hollowed object).
    Outline,
}

/// Rows of at least this many voxels per parallel task: smaller regions (single grains) are
/// counted on the calling thread, where rayon's splitting would cost more than it saves.
const MIN_VOXELS_PER_TASK: usize = 1 << 18;

/// The counting region packed into bits.
pub(crate) struct PackedRegion {
    /// Region extent (z, y, x) in voxels.
    ext: [usize; 3],
    /// Words per row, ceil(ex / 64); bits past ex are 0.
    wpr: usize,
    bits: Vec<u64>,
}

/// Inclusive (z, y, x) bounds of a set of voxels.
pub(crate) type Bounds = ([usize; 3], [usize; 3]);

fn merge(a: Option<Bounds>, b: Option<Bounds>) -> Option<Bounds> {
    match (a, b) {
        (None, x) | (x, None) => x,
        (Some((l1, h1)), Some((l2, h2))) => Some((
            std::array::from_fn(|k| l1[k].min(l2[k])),
            std::array::from_fn(|k| h1[k].max(h2[k])),
        )),
    }
}

impl PackedRegion {
    /// Packs the whole of `mask` ((z, y, x), C order, non-zero = object) and finds the object's
    /// bounding box in the same pass (from the packed words, while they are in cache), so the
    /// byte mask is read once. None when the mask has no object voxel.
    pub(crate) fn pack(mask: &[u8], shape: [usize; 3]) -> Option<(PackedRegion, Bounds)> {
        let [nz, ny, nx] = shape;
        let wpr = nx.div_ceil(64);
        let mut bits = vec![0u64; nz * ny * wpr];
        let slab = (ny * wpr).max(1);
        let min_len = (MIN_VOXELS_PER_TASK / (ny * nx).max(1)).max(1);
        let bounds = bits
            .par_chunks_mut(slab)
            .with_min_len(min_len)
            .enumerate()
            .map(|(z, plane)| {
                let mut b = None;
                for (y, row) in plane.chunks_mut(wpr).enumerate() {
                    let start = (z * ny + y) * nx;
                    pack_row(&mask[start..start + nx], row);
                    let Some(w0) = row.iter().position(|&w| w != 0) else {
                        continue;
                    };
                    let w1 = row.iter().rposition(|&w| w != 0).unwrap_or(w0);
                    let x0 = w0 * 64 + row[w0].trailing_zeros() as usize;
                    let x1 = w1 * 64 + 63 - row[w1].leading_zeros() as usize;
                    b = merge(b, Some(([z, y, x0], [z, y, x1])));
                }
                b
            })
            .reduce(|| None, merge)?;
        let ext = shape;
        Some((PackedRegion { ext, wpr, bits }, bounds))
    }

    /// The counting region `origin .. origin + ext`, which must contain every object voxel
    /// (the object's bounding box, or the array corner up to it). With the origin at the
    /// array corner the whole packed array is kept: boxes past the object hold no object
    /// voxel and a box reaching past it is not all object either way, so the counts are those
    /// of the region. Otherwise the rows are cut out, shifted by the origin's x.
    pub(crate) fn region(self, origin: [usize; 3], ext: [usize; 3]) -> PackedRegion {
        if origin == [0; 3] {
            return self;
        }
        let [_, ny, _] = self.ext;
        let [ez, ey, ex] = ext;
        let wpr = ex.div_ceil(64);
        let (q, r) = (origin[2] / 64, origin[2] % 64);
        let mut bits = vec![0u64; ez * ey * wpr];
        let min_len = (MIN_VOXELS_PER_TASK / (ey * ex).max(1)).max(1);
        bits.par_chunks_mut((ey * wpr).max(1))
            .with_min_len(min_len)
            .enumerate()
            .for_each(|(dz, plane)| {
                for (dy, dst) in plane.chunks_mut(wpr).enumerate() {
                    let s0 = ((origin[0] + dz) * ny + origin[1] + dy) * self.wpr;
                    let src = &self.bits[s0..s0 + self.wpr];
                    for (w, d) in dst.iter_mut().enumerate() {
                        let lo = src[q + w] >> r;
                        // Bits past the object are 0, so nothing needs masking at the end.
                        let hi = match src.get(q + w + 1) {
                            Some(&next) if r > 0 => next << (64 - r),
                            _ => 0,
                        };
                        *d = lo | hi;
                    }
                }
            });
        PackedRegion { ext, wpr, bits }
    }

    /// The outline of the packed object: its voxels with a 6-neighbour in the background,
    /// voxels outside the array counting as background. The region holds every object voxel,
    /// so a neighbour outside it is background too.
    pub(crate) fn into_outline(self) -> PackedRegion {
        let bits = outline_bits(&self.bits, self.ext, self.wpr);
        PackedRegion { bits, ..self }
    }

    /// Number of packed (object or outline) voxels in the whole region.
    fn total(&self) -> u64 {
        self.bits.iter().map(|w| w.count_ones() as u64).sum()
    }
}

/// Packs one row of bytes into bits (bit i of word w = voxel 64 w + i is non-zero).
fn pack_row(src: &[u8], dst: &mut [u64]) {
    let full = src.len() / 64;
    for (w, chunk) in dst.iter_mut().zip(src.chunks_exact(64)) {
        *w = pack64(chunk.try_into().expect("64-byte chunk"));
    }
    if let Some(w) = dst.get_mut(full) {
        *w = src[full * 64..]
            .iter()
            .enumerate()
            .fold(0u64, |m, (i, &b)| m | (((b != 0) as u64) << i));
    }
}

/// Non-zero flags of 64 bytes as one word. On x86-64 four SSE2 compare + movemask steps (SSE2
/// is part of the x86-64 baseline, so no run-time check is needed); the portable fold the
/// compiler widens to 64-bit lanes is the slower alternative (see docs/decisions.md, "Measurements behind code choices").
#[inline]
fn pack64(c: &[u8; 64]) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            __m128i, _mm_cmpeq_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_setzero_si128,
        };
        // SAFETY: SSE2 is always available on x86-64; the four unaligned 16-byte loads read
        // inside the 64-byte array.
        unsafe {
            let zero = _mm_setzero_si128();
            let mut m = 0u64;
            for k in 0..4 {
                let v = _mm_loadu_si128(c.as_ptr().add(16 * k) as *const __m128i);
                let is_zero = _mm_movemask_epi8(_mm_cmpeq_epi8(v, zero)) as u32 as u64 & 0xFFFF;
                m |= (!is_zero & 0xFFFF) << (16 * k);
            }
            m
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        c.iter()
            .enumerate()
            .fold(0u64, |m, (i, &b)| m | (((b != 0) as u64) << i))
    }
}

/// Object voxels with a 6-neighbour outside the object, word-parallel: a voxel is interior
/// when it and its six neighbours are all set; rows and bits outside the region are 0.
fn outline_bits(obj: &[u64], ext: [usize; 3], wpr: usize) -> Vec<u64> {
    let [ez, ey, _] = ext;
    let zero = vec![0u64; wpr];
    let row = |z: isize, y: isize| -> &[u64] {
        if z < 0 || y < 0 || z as usize >= ez || y as usize >= ey {
            &zero
        } else {
            let r = z as usize * ey + y as usize;
            &obj[r * wpr..(r + 1) * wpr]
        }
    };
    let mut out = vec![0u64; obj.len()];
    out.par_chunks_mut((ey * wpr).max(1))
        .enumerate()
        .for_each(|(z, plane)| {
            let z = z as isize;
            for (y, o) in plane.chunks_mut(wpr).enumerate() {
                let y = y as isize;
                let c = row(z, y);
                let (ym, yp, zm, zp) = (row(z, y - 1), row(z, y + 1), row(z - 1, y), row(z + 1, y));
                for w in 0..wpr {
                    // Bit i of `left` is voxel i - 1, of `right` voxel i + 1.
                    let left = (c[w] << 1) | if w > 0 { c[w - 1] >> 63 } else { 0 };
                    let right = (c[w] >> 1) | if w + 1 < wpr { c[w + 1] << 63 } else { 0 };
                    let interior = c[w] & left & right & ym[w] & yp[w] & zm[w] & zp[w];
                    o[w] = c[w] & !interior;
                }
            }
        });
    out
}

/// Reusable buffers of [`min_box_count`].
#[derive(Default)]
pub(crate) struct Scratch {
    or: Vec<u64>,
    and: Vec<u64>,
}

/// The x run of one box on the packed words: words w0..=w1, the first and last masked.
#[derive(Clone, Copy)]
struct Run {
    w0: usize,
    w1: usize,
    m0: u64,
    m1: u64,
    /// The run has all s voxels inside the region (else the box cannot be all object).
    whole: bool,
}

/// The x runs of the boxes of side `s` with grid offset `ox` over `ex` voxels.
fn runs(ex: usize, s: usize, ox: usize) -> Vec<Run> {
    let n = (ex + ox).div_ceil(s);
    (0..n)
        .map(|j| {
            let a = (j * s).saturating_sub(ox);
            let b = ((j + 1) * s - ox).min(ex);
            let (w0, w1) = (a / 64, (b - 1) / 64);
            let lo = !0u64 << (a % 64);
            let hi = !0u64 >> (63 - (b - 1) % 64);
            let (m0, m1) = if w0 == w1 {
                (lo & hi, lo & hi)
            } else {
                (lo, hi)
            };
            Run {
                w0,
                w1,
                m0,
                m1,
                whole: b - a == s,
            }
        })
        .collect()
}

/// Boxes of side `s` (voxels) counted by `mode`, minimised over every combination of the grid
/// offsets `offs` (each < s) on the three axes. A grid with offset o along an axis has boxes
/// [j s - o, (j + 1) s - o), j = 0, 1, ..., clipped to the region: box 0 holds the first
/// s - o voxels.
///
/// `scratch` holds the y-reduced rows between calls: reusing it across the sizes of a ladder
/// (largest first needed, for the smallest size) saves fresh pages, whose first touch costs
/// more than the reduction itself on some kernels.
pub(crate) fn min_box_count(
    p: &PackedRegion,
    s: usize,
    offs: &[usize],
    mode: CountMode,
    scratch: &mut Scratch,
) -> u64 {
    let [ez, ey, ex] = p.ext;
    let wpr = p.wpr;
    if s == 1 {
        // One-voxel boxes: every packed voxel is a box; none can hold both phases.
        return match mode {
            CountMode::Boundary => 0,
            CountMode::Mass | CountMode::Outline => p.total(),
        };
    }
    // Only the boundary count needs to know whether a box is all object.
    let need_all = mode == CountMode::Boundary;
    let nb = |e: usize, o: usize| (e + o).div_ceil(s);
    let x_runs: Vec<Vec<Run>> = offs.iter().map(|&ox| runs(ex, s, ox)).collect();
    let min_slices = (MIN_VOXELS_PER_TASK / (ey * ex).max(1)).max(1);
    let mut best = u64::MAX;
    for &oy in offs {
        let nby = nb(ey, oy);
        let plane = nby * wpr;
        // Stage y: OR (and AND) of the rows of every box row of every slice. A box row with
        // rows outside the region has AND 0: those voxels are background.
        let Scratch {
            or: y_or,
            and: y_and,
        } = scratch;
        y_or.clear();
        y_or.resize(ez * plane, 0);
        y_and.clear();
        y_and.resize(if need_all { ez * plane } else { 0 }, 0);
        let reduce_y = |z: usize, or: &mut [u64], and: &mut [u64]| {
            for by in 0..nby {
                let y0 = (by * s).saturating_sub(oy);
                let y1 = ((by + 1) * s - oy).min(ey);
                let (o, a) = (&mut or[by * wpr..(by + 1) * wpr], by * wpr);
                for y in y0..y1 {
                    let r = (z * ey + y) * wpr;
                    for (d, &v) in o.iter_mut().zip(&p.bits[r..r + wpr]) {
                        *d |= v;
                    }
                }
                if need_all && y1 - y0 == s {
                    let a = &mut and[a..a + wpr];
                    a.fill(!0);
                    for y in y0..y1 {
                        let r = (z * ey + y) * wpr;
                        for (d, &v) in a.iter_mut().zip(&p.bits[r..r + wpr]) {
                            *d &= v;
                        }
                    }
                }
            }
        };
        if need_all {
            y_or.par_chunks_mut(plane)
                .zip(y_and.par_chunks_mut(plane))
                .with_min_len(min_slices)
                .enumerate()
                .for_each(|(z, (o, a))| reduce_y(z, o, a));
        } else {
            y_or.par_chunks_mut(plane)
                .with_min_len(min_slices)
                .enumerate()
                .for_each(|(z, o)| reduce_y(z, o, &mut []));
        }
        for &oz in offs {
            let nbz = nb(ez, oz);
            let min_layers = (MIN_VOXELS_PER_TASK / (s * ey * ex).max(1)).max(1);
            // Per x offset, the boxes counted; summed over layers (integers: any order).
            let counts: Vec<u64> = (0..nbz)
                .into_par_iter()
                .with_min_len(min_layers)
                .map(|bz| {
                    let z0 = (bz * s).saturating_sub(oz);
                    let z1 = ((bz + 1) * s - oz).min(ez);
                    let mut or = vec![0u64; plane];
                    for z in z0..z1 {
                        for (d, &v) in or.iter_mut().zip(&y_or[z * plane..(z + 1) * plane]) {
                            *d |= v;
                        }
                    }
                    let and = if need_all && z1 - z0 == s {
                        let mut and = vec![!0u64; plane];
                        for z in z0..z1 {
                            for (d, &v) in and.iter_mut().zip(&y_and[z * plane..(z + 1) * plane]) {
                                *d &= v;
                            }
                        }
                        and
                    } else {
                        Vec::new()
                    };
                    x_runs
                        .iter()
                        .map(|rs| layer_count(&or, &and, nby, wpr, rs, mode))
                        .collect::<Vec<u64>>()
                })
                .reduce(
                    || vec![0; offs.len()],
                    |a, b| a.iter().zip(&b).map(|(x, y)| x + y).collect(),
                );
            best = best.min(counts.into_iter().min().unwrap_or(u64::MAX));
        }
    }
    best
}

/// Boxes of one box layer counted by `mode`, from the layer's OR (and AND, empty when no box
/// of the layer can be all object) per box row, for the x runs `rs`.
fn layer_count(
    or: &[u64],
    and: &[u64],
    nby: usize,
    wpr: usize,
    rs: &[Run],
    mode: CountMode,
) -> u64 {
    let mut n = 0u64;
    for by in 0..nby {
        let o = &or[by * wpr..(by + 1) * wpr];
        let a = if and.is_empty() {
            None
        } else {
            Some(&and[by * wpr..(by + 1) * wpr])
        };
        for r in rs {
            let any = o[r.w0] & r.m0 != 0
                || o[r.w1] & r.m1 != 0
                || o[r.w0 + 1..r.w1.max(r.w0 + 1)].iter().any(|&w| w != 0);
            let hit = match mode {
                CountMode::Mass | CountMode::Outline => any,
                CountMode::Boundary => {
                    let all = r.whole
                        && a.is_some_and(|a| {
                            a[r.w0] & r.m0 == r.m0
                                && a[r.w1] & r.m1 == r.m1
                                && a[r.w0 + 1..r.w1.max(r.w0 + 1)].iter().all(|&w| w == !0)
                        });
                    any && !all
                }
            };
            n += hit as u64;
        }
    }
    n
}
