//! Shape/spacing checks, neighbourhoods and small helpers used by every algorithm.
//!
//! Volumes are plain C-order slices indexed `z * ny * nx + y * nx + x` (x fastest) with a
//! shape `[nz, ny, nx]` and a spacing `[dz, dy, dx]` in metres, as in `grainbreak_volume`.

use crate::error::{Result, SegmentError};

/// Volume shape `[nz, ny, nx]`.
pub type Shape = [usize; 3];

/// Number of voxels of `shape`, with an overflow check.
pub fn n_voxels(shape: Shape) -> Result<usize> {
    shape[0]
        .checked_mul(shape[1])
        .and_then(|v| v.checked_mul(shape[2]))
        .ok_or(SegmentError::InvalidParameter {
            name: "shape",
            reason: format!("{shape:?} overflows usize"),
        })
}

/// Checks that `len` values fill `shape` and that the shape is not empty.
pub fn check_shape(len: usize, shape: Shape) -> Result<usize> {
    let n = n_voxels(shape)?;
    if n == 0 {
        return Err(SegmentError::Empty(shape));
    }
    if len != n {
        return Err(SegmentError::ShapeMismatch {
            len,
            shape,
            expected: n,
        });
    }
    Ok(n)
}

/// Checks that the spacing is finite and positive on every axis.
pub fn check_spacing(spacing: [f64; 3]) -> Result<()> {
    if spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
        Ok(())
    } else {
        Err(SegmentError::BadSpacing(spacing))
    }
}

/// Spacing divided by its smallest entry, so that distances come out in units of the finest
/// voxel edge. Algorithms that count in "voxels" (h = 1 voxel, min_distance) use this unit:
/// for isotropic data it is exactly the voxel, and squared distances stay exact integers in f32.
pub fn relative_spacing(spacing: [f64; 3]) -> ([f64; 3], f64) {
    let smin = spacing.iter().cloned().fold(f64::INFINITY, f64::min);
    (
        [spacing[0] / smin, spacing[1] / smin, spacing[2] / smin],
        smin,
    )
}

/// Neighbourhood used for connectivity of voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Connectivity {
    /// Face neighbours only (6 in 3D, 4 in a 2D slice).
    Six,
    /// Faces and edges (18 in 3D, 8 in 2D).
    Eighteen,
    /// Faces, edges and corners (26 in 3D, 8 in 2D).
    TwentySix,
}

impl Connectivity {
    /// Parses `6`, `18` or `26`.
    pub fn from_number(n: u32) -> Result<Self> {
        match n {
            6 => Ok(Self::Six),
            18 => Ok(Self::Eighteen),
            26 => Ok(Self::TwentySix),
            _ => Err(SegmentError::InvalidParameter {
                name: "connectivity",
                reason: format!("{n} is not 6, 18 or 26"),
            }),
        }
    }

    /// All offsets `(dz, dy, dx)` of the neighbourhood, excluding the centre, in raster order.
    pub fn offsets(self) -> Vec<[isize; 3]> {
        let mut v = Vec::new();
        for dz in -1isize..=1 {
            for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    let m = dz.abs() + dy.abs() + dx.abs();
                    let keep = match self {
                        Self::Six => m == 1,
                        Self::Eighteen => m == 1 || m == 2,
                        Self::TwentySix => m >= 1,
                    };
                    if keep {
                        v.push([dz, dy, dx]);
                    }
                }
            }
        }
        v
    }

    /// The offsets that precede the centre in raster order (half the neighbourhood), as used
    /// by one-pass raster-scan algorithms.
    pub fn backward_offsets(self) -> Vec<[isize; 3]> {
        self.offsets()
            .into_iter()
            .filter(|o| (o[0], o[1], o[2]) < (0, 0, 0))
            .collect()
    }
}

/// Precomputed neighbour table for fast interior/border handling: for voxel `(z, y, x)`,
/// returns the flat indices of in-bounds neighbours.
pub struct Neighbours {
    offsets: Vec<[isize; 3]>,
    flat: Vec<isize>,
    shape: Shape,
}

impl Neighbours {
    /// Builds the table for `shape` and `conn`.
    pub fn new(shape: Shape, conn: Connectivity) -> Self {
        let offsets = conn.offsets();
        Self::from_offsets(shape, offsets)
    }

    /// Builds the table from explicit offsets.
    pub fn from_offsets(shape: Shape, offsets: Vec<[isize; 3]>) -> Self {
        let (ny, nx) = (shape[1] as isize, shape[2] as isize);
        let flat = offsets
            .iter()
            .map(|o| o[0] * ny * nx + o[1] * nx + o[2])
            .collect();
        Self {
            offsets,
            flat,
            shape,
        }
    }

    /// Calls `f(neighbour_index)` for every in-bounds neighbour of flat index `i` at `(z, y, x)`.
    #[inline]
    pub fn for_each(&self, i: usize, z: usize, y: usize, x: usize, mut f: impl FnMut(usize)) {
        let [nz, ny, nx] = self.shape;
        let interior = z > 0 && y > 0 && x > 0 && z + 1 < nz && y + 1 < ny && x + 1 < nx;
        if interior {
            for &d in &self.flat {
                f((i as isize + d) as usize);
            }
        } else {
            for (k, o) in self.offsets.iter().enumerate() {
                let zz = z as isize + o[0];
                let yy = y as isize + o[1];
                let xx = x as isize + o[2];
                if zz >= 0
                    && yy >= 0
                    && xx >= 0
                    && (zz as usize) < nz
                    && (yy as usize) < ny
                    && (xx as usize) < nx
                {
                    f((i as isize + self.flat[k]) as usize);
                }
            }
        }
    }

    /// Offsets of the neighbourhood.
    pub fn offsets(&self) -> &[[isize; 3]] {
        &self.offsets
    }
}

/// `(z, y, x)` of flat index `i`.
#[inline]
pub fn unravel(i: usize, shape: Shape) -> (usize, usize, usize) {
    let plane = shape[1] * shape[2];
    let z = i / plane;
    let r = i - z * plane;
    (z, r / shape[2], r % shape[2])
}

/// scipy.ndimage "reflect" boundary (d c b a | a b c d | d c b a), valid for any offset.
#[inline]
pub fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m >= n { period - 1 - m } else { m }) as usize
}

/// Multiplicative (Fibonacci) hash for u32 keys (grey-level keys, voxel indices): the default
/// SipHash costs several times more per insert and the keys are not attacker-controlled.
#[derive(Default, Clone, Copy)]
pub(crate) struct KeyHasher(u64);

impl std::hash::Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u32(&mut self, k: u32) {
        self.0 = (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// A set of u32 keys with [`KeyHasher`].
pub(crate) type KeySet = std::collections::HashSet<u32, std::hash::BuildHasherDefault<KeyHasher>>;

/// A raw pointer that may be shared between rayon tasks that write provably disjoint
/// elements (different lines of a volume). Every use site states why the writes are disjoint.
#[derive(Clone, Copy)]
pub(crate) struct SyncPtr<T>(pub *mut T);
unsafe impl<T: Send> Send for SyncPtr<T> {}
unsafe impl<T: Send> Sync for SyncPtr<T> {}

impl<T> SyncPtr<T> {
    /// Accessor so closures capture the whole (Sync) wrapper, not the raw-pointer field.
    #[inline]
    pub(crate) fn get(self) -> *mut T {
        self.0
    }
}

/// Applies `f(line_in, line_out)` to every 1D line of `data` along `axis` (0 = z, 1 = y,
/// 2 = x), in parallel, in place. Lines are copied into a contiguous buffer first so that `f`
/// is a plain 1D routine; z and y lines are gathered in blocks of 16 neighbouring x so that
/// every cache line fetched is used fully. Results are independent of the thread count
/// because each line is processed by exactly one call.
pub fn for_each_line<T, F>(data: &mut [T], shape: Shape, axis: usize, f: F)
where
    T: Copy + Send + Sync + Default,
    F: Fn(&[T], &mut [T]) + Sync,
{
    use rayon::prelude::*;
    let [nz, ny, nx] = shape;
    match axis {
        2 => {
            data.par_chunks_mut(nx).for_each_init(
                || vec![T::default(); nx],
                |buf, row| {
                    buf.copy_from_slice(row);
                    f(buf, row);
                },
            );
        }
        1 => {
            data.par_chunks_mut(ny * nx).for_each_init(
                || (vec![T::default(); ny], vec![T::default(); ny]),
                |(a, b), plane| {
                    for x in 0..nx {
                        for y in 0..ny {
                            a[y] = plane[y * nx + x];
                        }
                        f(a, b);
                        for y in 0..ny {
                            plane[y * nx + x] = b[y];
                        }
                    }
                },
            );
        }
        0 => {
            const B: usize = 16;
            let plane = ny * nx;
            let ptr = SyncPtr(data.as_mut_ptr());
            // Tasks are (y, block of x): each touches the voxels {(z, y, x) : x in block},
            // which are disjoint between tasks, so the raw writes never alias.
            let nblocks = nx.div_ceil(B);
            (0..ny * nblocks).into_par_iter().for_each_init(
                || {
                    (
                        vec![T::default(); nz * B],
                        vec![T::default(); nz],
                        vec![T::default(); nz],
                    )
                },
                |(blk, a, b), t| {
                    let p = ptr.get();
                    let y = t / nblocks;
                    let x0 = (t % nblocks) * B;
                    let w = B.min(nx - x0);
                    for z in 0..nz {
                        let base = z * plane + y * nx + x0;
                        for k in 0..w {
                            // SAFETY: base + k < data.len(); see the disjointness note above.
                            blk[k * nz + z] = unsafe { *p.add(base + k) };
                        }
                    }
                    for k in 0..w {
                        a.copy_from_slice(&blk[k * nz..(k + 1) * nz]);
                        f(a, b);
                        blk[k * nz..(k + 1) * nz].copy_from_slice(b);
                    }
                    for z in 0..nz {
                        let base = z * plane + y * nx + x0;
                        for k in 0..w {
                            // SAFETY: as above.
                            unsafe { *p.add(base + k) = blk[k * nz + z] };
                        }
                    }
                },
            );
        }
        _ => panic!("axis must be 0, 1 or 2"),
    }
}
