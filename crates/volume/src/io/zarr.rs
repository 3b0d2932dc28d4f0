//! Zarr (v3, and v2 read) volumes through the `zarrs` crate, with the voxel size of OME-Zarr.
//!
//! Read: a folder with `zarr.json` (v3) or `.zgroup`/`.zarray` (v2). A group is read as
//! OME-Zarr: its first multiscale's first dataset, with the `scale` transform and the axes'
//! units giving the voxel size. A bare array gives none (grainbreak's own arrays carry
//! `grainbreak.spacing_m`). Leading axes of length 1 (t, c) are dropped; the last three are
//! (z, y, x).
//!
//! Write: an OME-Zarr 0.5 group (Zarr v3) with one array `0`, chunks of at most
//! 32 x 256 x 256 voxels, zstd level 3. The folder is written under a temporary name and
//! renamed, so an interrupted write never leaves a folder that looks complete.
//! [`write_zarr_from_slices`] fills it 32 slices at a time, so a TIFF stack larger than memory
//! converts with the memory of one chunk row.

use crate::error::{Result, VolumeError};
use crate::volume::{AnyVolume, Volume};
use crate::voxel::DType;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::{data_type, Array, ArrayBuilder};
use zarrs::filesystem::FilesystemStore;

/// Chunk shape of written arrays (z, y, x), clamped to the volume.
pub const CHUNK: [usize; 3] = [32, 256, 256];

pub(crate) fn zerr(path: &Path, e: impl std::fmt::Display) -> VolumeError {
    VolumeError::format(path, format!("Zarr: {e}"))
}

/// Whether `path` is a Zarr folder.
pub fn is_zarr(path: &Path) -> bool {
    path.is_dir()
        && (path.join("zarr.json").is_file()
            || path.join(".zarray").is_file()
            || path.join(".zgroup").is_file())
}

fn unit_m(unit: &str) -> Option<f64> {
    Some(match unit {
        "meter" | "metre" | "m" => 1.0,
        "millimeter" | "millimetre" | "mm" => 1e-3,
        "micrometer" | "micrometre" | "micron" | "um" | "µm" => 1e-6,
        "nanometer" | "nanometre" | "nm" => 1e-9,
        "angstrom" => 1e-10,
        _ => return None,
    })
}

/// The OME-Zarr level-0 dataset path and voxel size (z, y, x) in metres, from a group's
/// attributes (0.4: `multiscales` at the top; 0.5: under `ome`).
pub(crate) fn ome(
    attrs: &serde_json::Map<String, serde_json::Value>,
) -> Option<(String, Option<[f64; 3]>)> {
    let ms = attrs
        .get("ome")
        .and_then(|o| o.get("multiscales"))
        .or_else(|| attrs.get("multiscales"))?
        .get(0)?;
    let ds = ms.get("datasets")?.get(0)?;
    let path = ds.get("path")?.as_str()?.to_string();
    let scale: Option<Vec<f64>> = ds
        .get("coordinateTransformations")
        .and_then(|t| t.as_array())
        .and_then(|t| {
            t.iter()
                .find(|x| x.get("type").and_then(|v| v.as_str()) == Some("scale"))
        })
        .and_then(|s| s.get("scale"))
        .and_then(|s| serde_json::from_value(s.clone()).ok());
    let units: Vec<Option<f64>> = ms
        .get("axes")
        .and_then(|a| a.as_array())
        .map(|a| {
            a.iter()
                .map(|ax| ax.get("unit").and_then(|u| u.as_str()).and_then(unit_m))
                .collect()
        })
        .unwrap_or_default();
    let spacing = scale.and_then(|s| {
        let n = s.len();
        if n < 3 {
            return None;
        }
        let mut out = [0.0; 3];
        for k in 0..3 {
            let i = n - 3 + k;
            // An axis without a known unit: OME-Zarr leaves it unitless; it is not a length.
            let u = units.get(i).copied().flatten()?;
            out[k] = s[i] * u;
        }
        Some(out)
    });
    Some((path, spacing))
}

/// An opened Zarr array: the array of a plain array folder or of an OME-Zarr group's first
/// multiscale level, its voxel size (OME-Zarr scale, else grainbreak's own attribute), its
/// full shape and its element type. Every Zarr reader starts here, so the layouts accepted
/// and the messages are the same everywhere.
pub(crate) struct OpenedZarr {
    pub array: Array<FilesystemStore>,
    pub spacing_m: Option<[f64; 3]>,
    pub dims: Vec<usize>,
    pub dtype: DType,
}

/// Opens the Zarr array at `path` (metadata only; see [`OpenedZarr`]).
pub(crate) fn open_zarr(path: &Path) -> Result<OpenedZarr> {
    let store = Arc::new(FilesystemStore::new(path).map_err(|e| zerr(path, e))?);
    let (array_path, spacing) = match zarrs::group::Group::open(store.clone(), "/") {
        Ok(g) => match ome(g.attributes()) {
            Some((p, s)) => (format!("/{}", p.trim_start_matches('/')), s),
            None => {
                return Err(VolumeError::unsupported(
                    path,
                    "a Zarr group without OME-Zarr multiscales: give the array's folder itself",
                ))
            }
        },
        Err(_) => ("/".to_string(), None),
    };
    let array = Array::open(store, &array_path).map_err(|e| zerr(path, e))?;
    let spacing_m = spacing.or_else(|| {
        array
            .attributes()
            .get("grainbreak")
            .and_then(|g| g.get("spacing_m"))
            .and_then(|s| serde_json::from_value::<[f64; 3]>(s.clone()).ok())
    });
    let dims: Vec<usize> = array
        .shape()
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| zerr(path, "dimension beyond usize")))
        .collect::<Result<_>>()?;
    let dt = array.data_type();
    let dtype = if *dt == data_type::uint8() {
        DType::U8
    } else if *dt == data_type::uint16() {
        DType::U16
    } else if *dt == data_type::uint32() {
        DType::U32
    } else if *dt == data_type::float32() {
        DType::F32
    } else {
        return Err(VolumeError::unsupported(
            path,
            format!("Zarr data type {dt:?}: grainbreak reads uint8, uint16, uint32 and float32"),
        ));
    };
    Ok(OpenedZarr {
        array,
        spacing_m,
        dims,
        dtype,
    })
}

impl OpenedZarr {
    /// (z, y, x) and the number of leading axes of a 3D volume stored with leading axes of
    /// length 1 (t, c); `what` names the volume in the message when it is not one.
    pub fn zyx(&self, path: &Path, what: &str) -> Result<([usize; 3], usize)> {
        let n = self.dims.len();
        if n < 3 || self.dims[..n - 3].iter().any(|&d| d != 1) {
            return Err(VolumeError::unsupported(
                path,
                format!(
                    "Zarr array of shape {:?}: a 3D (z, y, x) {what} is needed",
                    self.dims
                ),
            ));
        }
        Ok((
            [self.dims[n - 3], self.dims[n - 2], self.dims[n - 1]],
            n - 3,
        ))
    }
}

/// Read a Zarr volume: (volume, voxel size if the metadata give one).
pub fn read_zarr(path: &Path) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    let OpenedZarr {
        array,
        spacing_m: spacing,
        dims,
        dtype,
    } = open_zarr(path)?;
    let n = dims.len();
    if n < 2 || dims[..n.saturating_sub(3)].iter().any(|&d| d != 1) {
        return Err(VolumeError::unsupported(
            path,
            format!("Zarr array of shape {dims:?}: grainbreak reads 2D or 3D (z, y, x) arrays"),
        ));
    }
    let s3 = if n == 2 {
        [1, dims[0], dims[1]]
    } else {
        [dims[n - 3], dims[n - 2], dims[n - 1]]
    };
    let shape: Vec<u64> = array.shape().to_vec();
    crate::budget::check_voxels(path, s3, dtype.size(), "Zarr array")?;
    let subset: Vec<std::ops::Range<u64>> = shape.iter().map(|&d| 0..d).collect();
    let sp = spacing.unwrap_or([1.0; 3]);
    let v = match dtype {
        DType::U8 => AnyVolume::U8(Volume::new(
            s3,
            sp,
            array
                .retrieve_array_subset::<Vec<u8>>(&subset)
                .map_err(|e| zerr(path, e))?,
        )?),
        DType::U16 => AnyVolume::U16(Volume::new(
            s3,
            sp,
            array
                .retrieve_array_subset::<Vec<u16>>(&subset)
                .map_err(|e| zerr(path, e))?,
        )?),
        DType::U32 => AnyVolume::U32(Volume::new(
            s3,
            sp,
            array
                .retrieve_array_subset::<Vec<u32>>(&subset)
                .map_err(|e| zerr(path, e))?,
        )?),
        DType::F32 => AnyVolume::F32(Volume::new(
            s3,
            sp,
            array
                .retrieve_array_subset::<Vec<f32>>(&subset)
                .map_err(|e| zerr(path, e))?,
        )?),
    };
    Ok((v, spacing))
}

/// Slabs of whole z-slices handed to [`write_zarr_from_slices`]: `fill(z0, buf)` writes slices
/// z0.. into `buf` (C order, as many slices as `buf` holds).
pub trait SliceSource {
    /// Fills `buf` with u8 slices from `_z0` on (sources of u8 volumes).
    fn fill_u8(&mut self, _z0: usize, _buf: &mut [u8]) -> Result<()> {
        unreachable!("a source fills the type it declares")
    }
    /// Fills `buf` with u16 slices from `_z0` on (sources of u16 volumes).
    fn fill_u16(&mut self, _z0: usize, _buf: &mut [u16]) -> Result<()> {
        unreachable!("a source fills the type it declares")
    }
    /// Fills `buf` with u32 slices from `_z0` on (sources of label volumes).
    fn fill_u32(&mut self, _z0: usize, _buf: &mut [u32]) -> Result<()> {
        unreachable!("a source fills the type it declares")
    }
    /// Fills `buf` with f32 slices from `_z0` on (sources of float volumes).
    fn fill_f32(&mut self, _z0: usize, _buf: &mut [f32]) -> Result<()> {
        unreachable!("a source fills the type it declares")
    }
}

pub(crate) fn temp_sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "volume.zarr".into());
    path.with_file_name(format!(".{name}.{tag}-{}", std::process::id()))
}

/// Write a Zarr volume of `shape` and `dtype` from `src`, 32 slices at a time, as an
/// OME-Zarr 0.5 group; atomically (temporary folder, then rename).
pub fn write_zarr_from_slices(
    path: &Path,
    shape: [usize; 3],
    dtype: DType,
    spacing_m: [f64; 3],
    src: &mut dyn SliceSource,
) -> Result<()> {
    let tmp = temp_sibling(path, "tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| VolumeError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| VolumeError::io(&tmp, e))?;
    let r = write_into(&tmp, shape, dtype, spacing_m, src);
    if let Err(e) = r {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // Replace an older folder only once the new one is complete.
    let old = temp_sibling(path, "old");
    let had_old = path.exists();
    if had_old {
        std::fs::rename(path, &old).map_err(|e| VolumeError::io(path, e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| VolumeError::io(path, e))?;
    if had_old {
        std::fs::remove_dir_all(&old).map_err(|e| VolumeError::io(&old, e))?;
    }
    Ok(())
}

/// An OME-Zarr 0.5 group in `dir` with one array `0` of `shape`, `dtype` and `chunk` (clamped
/// to the volume), zstd level 3, the voxel size in micrometres and in `grainbreak.spacing_m`.
pub(crate) fn create_array(
    dir: &Path,
    shape: [usize; 3],
    dtype: DType,
    sp: [f64; 3],
    chunk: [usize; 3],
) -> Result<Array<FilesystemStore>> {
    let store = Arc::new(FilesystemStore::new(dir).map_err(|e| zerr(dir, e))?);
    let um: Vec<f64> = sp.iter().map(|s| s * 1e6).collect();
    let attrs = serde_json::json!({
        "ome": {
            "version": "0.5",
            "multiscales": [{
                "name": "grainbreak",
                "axes": [
                    {"name": "z", "type": "space", "unit": "micrometer"},
                    {"name": "y", "type": "space", "unit": "micrometer"},
                    {"name": "x", "type": "space", "unit": "micrometer"}
                ],
                "datasets": [{
                    "path": "0",
                    "coordinateTransformations": [{"type": "scale", "scale": um}]
                }]
            }]
        }
    });
    zarrs::group::GroupBuilder::new()
        .attributes(attrs.as_object().cloned().unwrap_or_default())
        .build(store.clone(), "/")
        .map_err(|e| zerr(dir, e))?
        .store_metadata()
        .map_err(|e| zerr(dir, e))?;
    let chunk: Vec<u64> = (0..3)
        .map(|k| chunk[k].min(shape[k]).max(1) as u64)
        .collect();
    let dims: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let dt = match dtype {
        DType::U8 => data_type::uint8(),
        DType::U16 => data_type::uint16(),
        DType::U32 => data_type::uint32(),
        DType::F32 => data_type::float32(),
    };
    let mut b = match dtype {
        DType::F32 => ArrayBuilder::new(dims.clone(), chunk.clone(), dt, 0.0f32),
        DType::U8 => ArrayBuilder::new(dims.clone(), chunk.clone(), dt, 0u8),
        DType::U16 => ArrayBuilder::new(dims.clone(), chunk.clone(), dt, 0u16),
        DType::U32 => ArrayBuilder::new(dims.clone(), chunk.clone(), dt, 0u32),
    };
    b.bytes_to_bytes_codecs(vec![Arc::new(zarrs::array::codec::ZstdCodec::new(
        3, false,
    ))]);
    b.dimension_names(Some(["z", "y", "x"]));
    b.attributes(
        serde_json::json!({"grainbreak": {"spacing_m": sp}})
            .as_object()
            .cloned()
            .unwrap_or_default(),
    );
    let array = b.build(store, "/0").map_err(|e| zerr(dir, e))?;
    array.store_metadata().map_err(|e| zerr(dir, e))?;
    Ok(array)
}

fn write_into(
    dir: &Path,
    shape: [usize; 3],
    dtype: DType,
    sp: [f64; 3],
    src: &mut dyn SliceSource,
) -> Result<()> {
    let array = create_array(dir, shape, dtype, sp, CHUNK)?;
    let chunk: Vec<u64> = (0..3)
        .map(|k| CHUNK[k].min(shape[k]).max(1) as u64)
        .collect();
    let plane = shape[1] * shape[2];
    let slab = chunk[0] as usize;
    let mut z0 = 0;
    while z0 < shape[0] {
        let nz = slab.min(shape[0] - z0);
        let subset = [
            z0 as u64..(z0 + nz) as u64,
            0..shape[1] as u64,
            0..shape[2] as u64,
        ];
        macro_rules! slab_of {
            ($t:ty, $fill:ident) => {{
                let mut buf: Vec<$t> = vec![<$t>::default(); nz * plane];
                src.$fill(z0, &mut buf)?;
                array
                    .store_array_subset(&subset, buf)
                    .map_err(|e| zerr(dir, e))?;
            }};
        }
        match dtype {
            DType::U8 => slab_of!(u8, fill_u8),
            DType::U16 => slab_of!(u16, fill_u16),
            DType::U32 => slab_of!(u32, fill_u32),
            DType::F32 => slab_of!(f32, fill_f32),
        }
        z0 += nz;
    }
    Ok(())
}

/// A volume in memory as a slice source.
struct InMemory<'a>(&'a AnyVolume);

impl SliceSource for InMemory<'_> {
    fn fill_u8(&mut self, z0: usize, buf: &mut [u8]) -> Result<()> {
        copy(self.0, z0, buf, |v| match v {
            AnyVolume::U8(v) => Some(v.data()),
            _ => None,
        })
    }
    fn fill_u16(&mut self, z0: usize, buf: &mut [u16]) -> Result<()> {
        copy(self.0, z0, buf, |v| match v {
            AnyVolume::U16(v) => Some(v.data()),
            _ => None,
        })
    }
    fn fill_u32(&mut self, z0: usize, buf: &mut [u32]) -> Result<()> {
        copy(self.0, z0, buf, |v| match v {
            AnyVolume::U32(v) => Some(v.data()),
            _ => None,
        })
    }
    fn fill_f32(&mut self, z0: usize, buf: &mut [f32]) -> Result<()> {
        copy(self.0, z0, buf, |v| match v {
            AnyVolume::F32(v) => Some(v.data()),
            _ => None,
        })
    }
}

fn copy<T: Copy>(
    v: &AnyVolume,
    z0: usize,
    buf: &mut [T],
    data: impl Fn(&AnyVolume) -> Option<&[T]>,
) -> Result<()> {
    let d = data(v).ok_or_else(|| VolumeError::Invalid("slice source of another type".into()))?;
    let s = v.shape();
    let start = z0 * s[1] * s[2];
    buf.copy_from_slice(&d[start..start + buf.len()]);
    Ok(())
}

/// Write a volume in memory as Zarr (see the module docs).
pub fn write_zarr(path: &Path, v: &AnyVolume) -> Result<()> {
    write_zarr_from_slices(path, v.shape(), v.dtype(), v.spacing_m(), &mut InMemory(v))
}

/// A Zarr label volume read piece by piece (for measuring volumes larger than memory):
/// slabs of whole slices and boxes, as u32 labels.
pub struct ZarrLabels {
    path: PathBuf,
    array: Array<FilesystemStore>,
    /// (z, y, x) voxels.
    pub shape: [usize; 3],
    /// Voxel size (z, y, x), m, if the metadata give one.
    pub spacing_m: Option<[f64; 3]>,
    /// Leading axes of length 1 (t, c) before (z, y, x).
    lead: usize,
    dtype: DType,
}

impl ZarrLabels {
    /// Opens a Zarr label array (u32, or any unsigned type widened) for box reads.
    pub fn open(path: &Path) -> Result<ZarrLabels> {
        let z = open_zarr(path)?;
        let (s3, lead) = z.zyx(path, "label volume")?;
        if z.dtype == DType::F32 {
            return Err(VolumeError::unsupported(
                path,
                "Zarr data type float32: labels are uint8, uint16 or uint32",
            ));
        }
        let (array, spacing, dtype, n) = (z.array, z.spacing_m, z.dtype, lead + 3);
        Ok(ZarrLabels {
            path: path.to_path_buf(),
            array,
            shape: s3,
            spacing_m: spacing,
            lead: n - 3,
            dtype,
        })
    }

    /// Slices per slab that keeps to the array's chunking (whole chunk rows per read).
    pub fn slab_height(&self) -> usize {
        let lead = vec![0u64; self.lead + 3];
        self.array
            .chunk_shape(&lead)
            .ok()
            .and_then(|c| c.get(self.lead).map(|v| v.get() as usize))
            .unwrap_or(32)
            .clamp(1, self.shape[0].max(1))
    }

    /// The labels of the box `lo..=hi` (z, y, x), C order.
    pub fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u32>> {
        if (0..3).any(|k| lo[k] > hi[k] || hi[k] >= self.shape[k]) {
            return Err(VolumeError::invalid(
                "box",
                format!("box {lo:?}..={hi:?} outside {:?}", self.shape),
            ));
        }
        let mut subset: Vec<std::ops::Range<u64>> = vec![0..1; self.lead];
        subset.extend((0..3).map(|k| lo[k] as u64..hi[k] as u64 + 1));
        let p = &self.path;
        Ok(match self.dtype {
            DType::U8 => self
                .array
                .retrieve_array_subset::<Vec<u8>>(&subset)
                .map_err(|e| zerr(p, e))?
                .into_iter()
                .map(u32::from)
                .collect(),
            DType::U16 => self
                .array
                .retrieve_array_subset::<Vec<u16>>(&subset)
                .map_err(|e| zerr(p, e))?
                .into_iter()
                .map(u32::from)
                .collect(),
            _ => self
                .array
                .retrieve_array_subset::<Vec<u32>>(&subset)
                .map_err(|e| zerr(p, e))?,
        })
    }

    /// Like [`Self::read_box`], but read in pieces of at most `piece_bytes` (rounded up to
    /// whole stored chunk rows) copied into the result: a read of a box holds its decoded
    /// bytes and the converted copy at once, so one large read of a band of slices peaks at
    /// twice its size (bench/scale/README.md); pieces keep the peak at the box plus twice one
    /// piece.
    pub fn read_box_in_pieces(
        &self,
        lo: [usize; 3],
        hi: [usize; 3],
        piece_bytes: usize,
    ) -> Result<Vec<u32>> {
        if (0..3).any(|k| lo[k] > hi[k] || hi[k] >= self.shape[k]) {
            return Err(VolumeError::invalid(
                "box",
                format!("box {lo:?}..={hi:?} outside {:?}", self.shape),
            ));
        }
        let lead = vec![0u64; self.lead + 3];
        let chunk: [usize; 3] = self
            .array
            .chunk_shape(&lead)
            .ok()
            .map(|c| std::array::from_fn(|k| c[self.lead + k].get() as usize))
            .unwrap_or(CHUNK);
        let n: [usize; 3] = std::array::from_fn(|k| hi[k] - lo[k] + 1);
        let row_bytes = n[2] * 4;
        // Rows per piece: whole chunk rows of y where that fits, at least one chunk row.
        let rows = (piece_bytes / (row_bytes * chunk[0].min(n[0])).max(1))
            .max(1)
            .div_ceil(chunk[1])
            .max(1)
            * chunk[1];
        let mut out = vec![0u32; n[0] * n[1] * n[2]];
        let mut z = lo[0];
        while z <= hi[0] {
            // Up to the next chunk boundary in z, so that no chunk is decoded twice per column.
            let ze = ((z / chunk[0] + 1) * chunk[0] - 1).min(hi[0]);
            let mut y = lo[1];
            while y <= hi[1] {
                let ye = (((y / chunk[1]) * chunk[1] + rows) - 1).min(hi[1]);
                let part = self.read_box([z, y, lo[2]], [ze, ye, hi[2]])?;
                let (pz, py) = (ze - z + 1, ye - y + 1);
                for dz in 0..pz {
                    for dy in 0..py {
                        let src = (dz * py + dy) * n[2];
                        let dst = ((z - lo[0] + dz) * n[1] + (y - lo[1] + dy)) * n[2];
                        out[dst..dst + n[2]].copy_from_slice(&part[src..src + n[2]]);
                    }
                }
                y = ye + 1;
            }
            z = ze + 1;
        }
        Ok(out)
    }
}
