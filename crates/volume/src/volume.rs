//! The `Volume` type: a 3D array with its physical voxel spacing.

use crate::error::{Result, VolumeError};
use crate::voxel::{DType, Voxel};
use std::sync::Arc;

/// Storage of the voxels: owned, or a read-only memory map of a raw file in native byte order
/// (so a 5.5 GB scan costs no copy and no RAM until touched).
#[derive(Clone)]
enum Storage<T> {
    Owned(Vec<T>),
    Mapped {
        map: Arc<memmap2::Mmap>,
        offset: usize,
        len: usize,
    },
}

/// A 3D image with shape `(z, y, x)`, C order (x fastest), voxel spacing and origin in metres.
#[derive(Clone)]
pub struct Volume<T: Voxel> {
    shape: [usize; 3],
    spacing_m: [f64; 3],
    origin_m: [f64; 3],
    data: Storage<T>,
}

impl<T: Voxel> std::fmt::Debug for Volume<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Volume")
            .field("dtype", &T::DTYPE)
            .field("shape", &self.shape)
            .field("spacing_m", &self.spacing_m)
            .field("origin_m", &self.origin_m)
            .finish()
    }
}

pub(crate) fn check_geometry(shape: [usize; 3], spacing_m: [f64; 3]) -> Result<usize> {
    if shape.contains(&0) {
        return Err(VolumeError::Invalid(format!(
            "zero-size volume (shape {shape:?})"
        )));
    }
    if spacing_m.iter().any(|s| !s.is_finite() || *s <= 0.0) {
        return Err(VolumeError::Invalid(format!(
            "voxel spacing must be positive and finite, got {spacing_m:?} m"
        )));
    }
    shape
        .iter()
        .try_fold(1usize, |a, &n| a.checked_mul(n))
        .ok_or_else(|| VolumeError::Invalid(format!("shape {shape:?} overflows")))
}

impl<T: Voxel> Volume<T> {
    /// Build a volume from C-ordered data. Fails on a zero dimension, a non-positive spacing or a
    /// data length that does not match the shape.
    pub fn new(shape: [usize; 3], spacing_m: [f64; 3], data: Vec<T>) -> Result<Self> {
        let n = check_geometry(shape, spacing_m)?;
        if data.len() != n {
            return Err(VolumeError::Invalid(format!(
                "shape {shape:?} needs {n} voxels, got {}",
                data.len()
            )));
        }
        Ok(Self {
            shape,
            spacing_m,
            origin_m: [0.0; 3],
            data: Storage::Owned(data),
        })
    }

    /// A volume filled with one value.
    pub fn filled(shape: [usize; 3], spacing_m: [f64; 3], value: T) -> Result<Self> {
        let n = check_geometry(shape, spacing_m)?;
        Self::new(shape, spacing_m, vec![value; n])
    }

    /// A volume viewing `len` elements of a memory map starting at byte `offset` (native order).
    pub(crate) fn from_map(
        shape: [usize; 3],
        spacing_m: [f64; 3],
        map: Arc<memmap2::Mmap>,
        offset: usize,
    ) -> Result<Self> {
        let n = check_geometry(shape, spacing_m)?;
        let need = n * std::mem::size_of::<T>();
        if offset + need > map.len() || offset % std::mem::align_of::<T>() != 0 {
            return Err(VolumeError::Invalid(
                "memory map too short or misaligned".into(),
            ));
        }
        Ok(Self {
            shape,
            spacing_m,
            origin_m: [0.0; 3],
            data: Storage::Mapped {
                map,
                offset,
                len: n,
            },
        })
    }

    /// The same volume with its origin (x, y, z of voxel (0, 0, 0)), m.
    pub fn with_origin(mut self, origin_m: [f64; 3]) -> Self {
        self.origin_m = origin_m;
        self
    }

    /// The same volume with a new voxel size (z, y, x), m (finite and positive).
    pub fn with_spacing(mut self, spacing_m: [f64; 3]) -> Result<Self> {
        check_geometry(self.shape, spacing_m)?;
        self.spacing_m = spacing_m;
        Ok(self)
    }

    /// [nz, ny, nx].
    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }
    /// Voxel size (z, y, x), m.
    pub fn spacing_m(&self) -> [f64; 3] {
        self.spacing_m
    }
    /// Position of voxel (0, 0, 0), m.
    pub fn origin_m(&self) -> [f64; 3] {
        self.origin_m
    }
    /// Element type.
    pub fn dtype(&self) -> DType {
        T::DTYPE
    }
    /// Voxels.
    pub fn len(&self) -> usize {
        self.shape[0] * self.shape[1] * self.shape[2]
    }
    /// Whether it has no voxels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Whether the data is memory-mapped from a file rather than owned.
    pub fn is_mapped(&self) -> bool {
        matches!(self.data, Storage::Mapped { .. })
    }

    /// The voxels, C order (z slowest).
    pub fn data(&self) -> &[T] {
        match &self.data {
            Storage::Owned(v) => v,
            Storage::Mapped { map, offset, len } => {
                bytemuck::cast_slice(&map[*offset..*offset + *len * std::mem::size_of::<T>()])
            }
        }
    }

    /// Mutable access; a memory-mapped volume is copied into memory first.
    pub fn data_mut(&mut self) -> &mut [T] {
        if let Storage::Mapped { .. } = self.data {
            self.data = Storage::Owned(self.data().to_vec());
        }
        match &mut self.data {
            Storage::Owned(v) => v,
            Storage::Mapped { .. } => unreachable!(),
        }
    }

    /// The voxels as an owned vector (copied when mapped).
    pub fn into_vec(self) -> Vec<T> {
        match self.data {
            Storage::Owned(v) => v,
            Storage::Mapped { .. } => self.data().to_vec(),
        }
    }

    /// Linear index of voxel (z, y, x).
    #[inline]
    pub fn idx(&self, z: usize, y: usize, x: usize) -> usize {
        (z * self.shape[1] + y) * self.shape[2] + x
    }

    /// Value of voxel (z, y, x).
    #[inline]
    pub fn get(&self, z: usize, y: usize, x: usize) -> T {
        self.data()[self.idx(z, y, x)]
    }

    /// One z-slice as a C-ordered `(y, x)` slice.
    pub fn slice_z(&self, z: usize) -> &[T] {
        let n = self.shape[1] * self.shape[2];
        &self.data()[z * n..(z + 1) * n]
    }

    /// Element-wise conversion keeping shape, spacing and origin.
    pub fn map<U: Voxel>(&self, f: impl Fn(T) -> U + Sync) -> Volume<U> {
        use rayon::prelude::*;
        let data: Vec<U> = self.data().par_iter().map(|&v| f(v)).collect();
        Volume {
            shape: self.shape,
            spacing_m: self.spacing_m,
            origin_m: self.origin_m,
            data: Storage::Owned(data),
        }
    }

    /// Physical extent (z, y, x) in metres.
    pub fn extent_m(&self) -> [f64; 3] {
        [
            self.shape[0] as f64 * self.spacing_m[0],
            self.shape[1] as f64 * self.spacing_m[1],
            self.shape[2] as f64 * self.spacing_m[2],
        ]
    }
}

/// A volume of any supported element type, as returned by the readers.
#[derive(Clone, Debug)]
pub enum AnyVolume {
    /// 8-bit grey values.
    U8(Volume<u8>),
    /// 16-bit grey values.
    U16(Volume<u16>),
    /// Labels (or 32-bit integers).
    U32(Volume<u32>),
    /// Float grey values.
    F32(Volume<f32>),
}

macro_rules! each {
    ($s:expr, $v:ident => $e:expr) => {
        match $s {
            AnyVolume::U8($v) => $e,
            AnyVolume::U16($v) => $e,
            AnyVolume::U32($v) => $e,
            AnyVolume::F32($v) => $e,
        }
    };
}
pub(crate) use each;

impl AnyVolume {
    /// Element type.
    pub fn dtype(&self) -> DType {
        each!(self, v => v.dtype())
    }
    /// [nz, ny, nx].
    pub fn shape(&self) -> [usize; 3] {
        each!(self, v => v.shape())
    }
    /// Voxel size (z, y, x), m.
    pub fn spacing_m(&self) -> [f64; 3] {
        each!(self, v => v.spacing_m())
    }
    /// Position of voxel (0, 0, 0), m.
    pub fn origin_m(&self) -> [f64; 3] {
        each!(self, v => v.origin_m())
    }
    /// Voxels.
    pub fn len(&self) -> usize {
        each!(self, v => v.len())
    }
    /// Whether it has no voxels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Replaces the voxel size (finite and positive).
    pub fn set_spacing(&mut self, spacing_m: [f64; 3]) -> Result<()> {
        check_geometry(self.shape(), spacing_m)?;
        each!(self, v => v.spacing_m = spacing_m);
        Ok(())
    }
    /// Replaces the origin.
    pub fn set_origin(&mut self, origin_m: [f64; 3]) {
        each!(self, v => v.origin_m = origin_m);
    }
    /// Grey values as f32 (for filters and thresholds).
    pub fn to_f32(&self) -> Volume<f32> {
        each!(self, v => v.map(|x| x.to_f64() as f32))
    }
    /// Integer volumes read as labels (0 = background). Float volumes are refused, because a
    /// label image stored as float is almost always a mistake worth hearing about.
    pub fn into_labels(self) -> Result<Volume<u32>> {
        match self {
            AnyVolume::U8(v) => Ok(v.map(|x| x as u32)),
            AnyVolume::U16(v) => Ok(v.map(|x| x as u32)),
            AnyVolume::U32(v) => Ok(v),
            AnyVolume::F32(_) => Err(VolumeError::Invalid(
                "a float volume cannot be used as labels: labels must be an integer volume".into(),
            )),
        }
    }
}

impl From<Volume<u8>> for AnyVolume {
    fn from(v: Volume<u8>) -> Self {
        AnyVolume::U8(v)
    }
}
impl From<Volume<u16>> for AnyVolume {
    fn from(v: Volume<u16>) -> Self {
        AnyVolume::U16(v)
    }
}
impl From<Volume<u32>> for AnyVolume {
    fn from(v: Volume<u32>) -> Self {
        AnyVolume::U32(v)
    }
}
impl From<Volume<f32>> for AnyVolume {
    fn from(v: Volume<f32>) -> Self {
        AnyVolume::F32(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_checks_length_and_geometry() {
        assert!(Volume::<u8>::new([2, 2, 2], [1e-6; 3], vec![0; 7]).is_err());
        assert!(Volume::<u8>::new([0, 2, 2], [1e-6; 3], vec![]).is_err());
        assert!(Volume::<u8>::new([1, 1, 1], [0.0, 1e-6, 1e-6], vec![0]).is_err());
        assert!(Volume::<u8>::new([1, 1, 1], [f64::NAN, 1e-6, 1e-6], vec![0]).is_err());
        let v = Volume::<u16>::new([2, 3, 4], [1e-6; 3], (0..24).collect()).unwrap();
        assert_eq!(v.get(1, 2, 3), 23);
        assert_eq!(v.get(1, 0, 0), 12);
        assert_eq!(v.slice_z(1)[0], 12);
    }

    #[test]
    fn float_labels_refused() {
        let v = Volume::<f32>::new([1, 1, 2], [1e-6; 3], vec![0.0, 1.0]).unwrap();
        assert!(AnyVolume::F32(v).into_labels().is_err());
    }
}
