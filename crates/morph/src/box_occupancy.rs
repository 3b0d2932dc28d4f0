//! Occupancy counts of grid boxes of any size, for [`crate::box_count`].
//!
//! The object (or its outline) is packed into bits, one row of 64-bit words per (z, y) line of
//! the counting region, with the running popcount of each row kept at word granularity. The
//! number of object voxels in any run [a, b) of a row is then P(b) - P(a), with
//! P(x) = prefix[x / 64] + popcount(word[x / 64] below bit x % 64): two lookups whatever the
//! box size. A box of side s is summed separably: rows into (z, box-y, box-x) partial sums
//! (one O(1) run count per row and box column), then s of those planes per box layer. A size
//! therefore costs about N/s + N/s² operations instead of a pass over all N voxels, which is
//! what makes PoreSpy's ladder of large boxes (10 to 128 voxels) cheap, and the packed mask
//! (N/8 bytes) stays in cache where the byte mask would not.
//!
//! Exact sums (not only "any") are kept so that the boundary test "holds both phases",
//! 0 < n < s³, is exact too; voxels outside the region are background, so a box reaching past
//! the region never counts as full. Everything is integer arithmetic: the counts do not
//! depend on the number of threads.

use crate::boxcount::CountMode;
use crate::error::MorphError;
use rayon::prelude::*;

/// Rows of at least this many voxels per parallel task: smaller regions (single grains) are
/// counted on the calling thread, where rayon's splitting would cost more than it saves.
const MIN_VOXELS_PER_TASK: usize = 1 << 18;

/// The counting region packed into bits, with per-row word prefix popcounts.
pub(crate) struct PackedRegion {
    /// Region extent (z, y, x) in voxels.
    ext: [usize; 3],
    /// Words per row: ceil(ex / 64) plus one zero word, so P(ex) reads inside the row.
    wpr: usize,
    bits: Vec<u64>,
    /// prefix[row * wpr + w] = object voxels of the row in words 0..w.
    prefix: Vec<u32>,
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
    ) -> Result<PackedRegion, MorphError> {
        let [_, ny, nx] = shape;
        let [ez, ey, ex] = ext;
        if ex > u32::MAX as usize {
            return Err(MorphError::BadParameter {
                name: "shape",
                msg: format!("{ex} voxels along x: rows longer than 2^32 - 1 are not supported"),
            });
        }
        let wpr = ex / 64 + 1;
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
        let mut prefix = vec![0u32; bits.len()];
        prefix
            .par_chunks_mut(slab.max(1))
            .zip(bits.par_chunks(slab.max(1)))
            .with_min_len(min_len)
            .for_each(|(p, b)| {
                for (pr, br) in p.chunks_mut(wpr).zip(b.chunks(wpr)) {
                    let mut acc = 0u32;
                    for (pw, bw) in pr.iter_mut().zip(br) {
                        *pw = acc;
                        acc += bw.count_ones();
                    }
                }
            });
        Ok(PackedRegion {
            ext,
            wpr,
            bits,
            prefix,
        })
    }

    /// Number of packed (object or outline) voxels in the whole region.
    fn total(&self) -> u64 {
        (0..self.ext[0] * self.ext[1])
            .map(|row| {
                let last = row * self.wpr + self.wpr - 1;
                (self.prefix[last] + self.bits[last].count_ones()) as u64
            })
            .sum()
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

/// Boxes of side `s` (voxels) counted by `mode`, minimised over every combination of the grid
/// offsets `offs` (each < s) on the three axes. A grid with offset o along an axis has boxes
/// [j s - o, (j + 1) s - o), j = 0, 1, ..., clipped to the region: box 0 holds the first
/// s - o voxels.
pub(crate) fn min_box_count(
    p: &PackedRegion,
    s: usize,
    offs: &[usize],
    mode: CountMode,
) -> Result<u64, MorphError> {
    let [ez, ey, ex] = p.ext;
    if s == 1 {
        // One-voxel boxes: every packed voxel is a box; none can hold both phases.
        return Ok(match mode {
            CountMode::Boundary => 0,
            CountMode::Mass | CountMode::Outline => p.total(),
        });
    }
    // A (z, box-y, box-x) partial sum is at most min(s, ey) * min(s, ex) voxels.
    if (s.min(ey) as u64) * (s.min(ex) as u64) > u32::MAX as u64 {
        return Err(MorphError::BadParameter {
            name: "sizes",
            msg: format!("box size {s} over a {ey} x {ex} slice overflows the 32-bit sums"),
        });
    }
    let full = (s as u128).pow(3);
    let nb = |e: usize, o: usize| (e + o).div_ceil(s);
    let mut best = u64::MAX;
    for &ox in offs {
        let nbx = nb(ex, ox);
        // Word index and low-bit mask of every box edge along x.
        let edges: Vec<(usize, u64)> = (0..=nbx)
            .map(|j| {
                let x = (j * s).saturating_sub(ox).min(ex);
                (x >> 6, (1u64 << (x & 63)) - 1)
            })
            .collect();
        for &oy in offs {
            let nby = nb(ey, oy);
            let plane = nby * nbx;
            let mut sums = vec![0u32; ez * plane];
            let min_len = (MIN_VOXELS_PER_TASK / (ey * ex).max(1)).max(1);
            sums.par_chunks_mut(plane)
                .with_min_len(min_len)
                .enumerate()
                .for_each(|(z, out)| row_sums(p, z, s, oy, &edges, out));
            for &oz in offs {
                let nbz = nb(ez, oz);
                let min_layers = (MIN_VOXELS_PER_TASK / (s * ey * ex).max(1)).max(1);
                let n: u64 = (0..nbz)
                    .into_par_iter()
                    .with_min_len(min_layers)
                    .map(|bz| {
                        let z0 = (bz * s).saturating_sub(oz);
                        let z1 = ((bz + 1) * s - oz).min(ez);
                        layer_count(&sums[z0 * plane..z1 * plane], plane, full, mode)
                    })
                    .sum();
                best = best.min(n);
            }
        }
    }
    Ok(best)
}

/// Partial sums of slice `z`: out[by * nbx + bx] = packed voxels of the slice inside box
/// column (by, bx), for boxes of side `s` with y offset `oy` and the x edges `edges`.
#[inline]
fn row_sums(
    p: &PackedRegion,
    z: usize,
    s: usize,
    oy: usize,
    edges: &[(usize, u64)],
    out: &mut [u32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU has been checked to support POPCNT, the only feature enabled.
            unsafe { row_sums_popcnt(p, z, s, oy, edges, out) };
            return;
        }
    }
    row_sums_generic(p, z, s, oy, edges, out)
}

/// [`row_sums_generic`] compiled with the POPCNT instruction: `count_ones` is otherwise a
/// dozen bit operations on the baseline x86-64 target, and it is the inner loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
unsafe fn row_sums_popcnt(
    p: &PackedRegion,
    z: usize,
    s: usize,
    oy: usize,
    edges: &[(usize, u64)],
    out: &mut [u32],
) {
    row_sums_generic(p, z, s, oy, edges, out)
}

#[inline(always)]
fn row_sums_generic(
    p: &PackedRegion,
    z: usize,
    s: usize,
    oy: usize,
    edges: &[(usize, u64)],
    out: &mut [u32],
) {
    let [_, ey, _] = p.ext;
    let nbx = edges.len() - 1;
    for y in 0..ey {
        let by = (y + oy) / s;
        let base = (z * ey + y) * p.wpr;
        let bits = &p.bits[base..base + p.wpr];
        let pre = &p.prefix[base..base + p.wpr];
        let dst = &mut out[by * nbx..(by + 1) * nbx];
        let at = |&(w, m): &(usize, u64)| pre[w] + (bits[w] & m).count_ones();
        let mut prev = at(&edges[0]);
        for (d, e) in dst.iter_mut().zip(&edges[1..]) {
            let next = at(e);
            *d += next - prev;
            prev = next;
        }
    }
}

/// Boxes of one box layer that `mode` counts, from the partial sums of its slices.
fn layer_count(slices: &[u32], plane: usize, full: u128, mode: CountMode) -> u64 {
    let mut acc = vec![0u64; plane];
    for sl in slices.chunks(plane) {
        for (a, &v) in acc.iter_mut().zip(sl) {
            *a += v as u64;
        }
    }
    match mode {
        CountMode::Mass | CountMode::Outline => acc.iter().filter(|&&n| n > 0).count() as u64,
        CountMode::Boundary => acc.iter().filter(|&&n| n > 0 && (n as u128) < full).count() as u64,
    }
}
