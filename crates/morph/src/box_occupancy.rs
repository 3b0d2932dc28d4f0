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

use crate::boxcount::CountMode;
use rayon::prelude::*;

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

impl PackedRegion {
    /// Packs the region `origin .. origin + ext` of `mask` ((z, y, x), C order, non-zero =
    /// object). For [`CountMode::Outline`] the packed voxels are the object voxels with a
    /// 6-neighbour in the background, voxels outside the array counting as background. The
    /// region must contain every object voxel (it is the object's bounding box, or the array
    /// corner up to it), so a neighbour outside the region is background too and the outline
    /// can be found from the packed region alone.
    pub(crate) fn pack(
        mask: &[u8],
        shape: [usize; 3],
        origin: [usize; 3],
        ext: [usize; 3],
        mode: CountMode,
    ) -> PackedRegion {
        let [_, ny, nx] = shape;
        let [ez, ey, ex] = ext;
        let wpr = ex.div_ceil(64);
        let mut bits = vec![0u64; ez * ey * wpr];
        let slab = ey * wpr;
        let min_len = (MIN_VOXELS_PER_TASK / (ey * ex).max(1)).max(1);
        bits.par_chunks_mut(slab.max(1))
            .with_min_len(min_len)
            .enumerate()
            .for_each(|(dz, plane)| {
                for (dy, row) in plane.chunks_mut(wpr).enumerate() {
                    let start = ((origin[0] + dz) * ny + origin[1] + dy) * nx + origin[2];
                    pack_row(&mask[start..start + ex], row);
                }
            });
        if mode == CountMode::Outline {
            bits = outline_bits(&bits, ext, wpr);
        }
        PackedRegion { ext, wpr, bits }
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
/// is part of the x86-64 baseline, so no run-time check is needed); a portable fold, which the
/// compiler widens to 64-bit lanes, took several times longer and dominated the counting.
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
pub(crate) fn min_box_count(p: &PackedRegion, s: usize, offs: &[usize], mode: CountMode) -> u64 {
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
        let mut y_or = vec![0u64; ez * plane];
        let mut y_and = vec![0u64; if need_all { ez * plane } else { 0 }];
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
