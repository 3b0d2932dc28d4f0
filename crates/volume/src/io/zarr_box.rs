//! Zarr volumes read and written box by box, for the chunked segmentation of volumes larger
//! than memory: [`ZarrBoxReader`] reads any box of a grey volume in its own data type,
//! [`ZarrBoxWriter`] builds a label volume box by box under a temporary name and renames it
//! when [`ZarrBoxWriter::finish`] is called (an interrupted run leaves no folder that looks
//! complete; the temporary folder is removed when the writer is dropped unfinished).

use super::zarr::{create_array, open_zarr, temp_sibling, zerr};
use crate::error::{Result, VolumeError};
use crate::voxel::DType;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::{data_type, Array};
use zarrs::filesystem::FilesystemStore;

/// A Zarr volume (array or OME-Zarr group) read box by box.
pub struct ZarrBoxReader {
    path: PathBuf,
    array: Array<FilesystemStore>,
    /// (z, y, x) voxels.
    pub shape: [usize; 3],
    /// Voxel size (z, y, x), m, if the metadata give one.
    pub spacing_m: Option<[f64; 3]>,
    /// Stored data type.
    pub dtype: DType,
    lead: usize,
}

impl ZarrBoxReader {
    /// Open the volume at `path` (metadata only).
    pub fn open(path: &Path) -> Result<ZarrBoxReader> {
        let z = open_zarr(path)?;
        let (s3, lead) = z.zyx(path, "volume")?;
        let (array, spacing, dtype, n) = (z.array, z.spacing_m, z.dtype, lead + 3);
        Ok(ZarrBoxReader {
            path: path.to_path_buf(),
            array,
            shape: s3,
            spacing_m: spacing,
            dtype,
            lead: n - 3,
        })
    }

    fn subset(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<std::ops::Range<u64>>> {
        if (0..3).any(|k| lo[k] >= hi[k] || hi[k] > self.shape[k]) {
            return Err(VolumeError::invalid(
                "box",
                format!("box {lo:?}..{hi:?} outside {:?}", self.shape),
            ));
        }
        let mut s: Vec<std::ops::Range<u64>> = vec![0..1; self.lead];
        s.extend((0..3).map(|k| lo[k] as u64..hi[k] as u64));
        Ok(s)
    }

    /// The box `lo..hi` (half-open), C order, of a `uint8` volume.
    pub fn read_box_u8(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u8>> {
        self.typed(DType::U8)?;
        let s = self.subset(lo, hi)?;
        self.array
            .retrieve_array_subset::<Vec<u8>>(&s)
            .map_err(|e| zerr(&self.path, e))
    }
    /// As [`Self::read_box_u8`], `uint16`.
    pub fn read_box_u16(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u16>> {
        self.typed(DType::U16)?;
        let s = self.subset(lo, hi)?;
        self.array
            .retrieve_array_subset::<Vec<u16>>(&s)
            .map_err(|e| zerr(&self.path, e))
    }
    /// As [`Self::read_box_u8`], `uint32`.
    pub fn read_box_u32(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u32>> {
        self.typed(DType::U32)?;
        let s = self.subset(lo, hi)?;
        self.array
            .retrieve_array_subset::<Vec<u32>>(&s)
            .map_err(|e| zerr(&self.path, e))
    }
    /// As [`Self::read_box_u8`], `float32`.
    pub fn read_box_f32(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<f32>> {
        self.typed(DType::F32)?;
        let s = self.subset(lo, hi)?;
        self.array
            .retrieve_array_subset::<Vec<f32>>(&s)
            .map_err(|e| zerr(&self.path, e))
    }

    fn typed(&self, want: DType) -> Result<()> {
        if self.dtype != want {
            return Err(VolumeError::invalid(
                "box",
                format!(
                    "{}: read as {want:?} but stored as {:?}",
                    self.path.display(),
                    self.dtype
                ),
            ));
        }
        Ok(())
    }
}

/// A `uint32` label volume written box by box as OME-Zarr 0.5 (module docs).
pub struct ZarrBoxWriter {
    path: PathBuf,
    tmp: PathBuf,
    array: Option<Array<FilesystemStore>>,
    shape: [usize; 3],
    spacing_m: [f64; 3],
    /// Leave the temporary folder in place when dropped unfinished (a resumable run).
    keep: bool,
}

/// The temporary folder of a resumable writer for `path`: a fixed name (no process id), so
/// that the next run finds it.
pub fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "volume.zarr".into());
    path.with_file_name(format!(".{name}.partial"))
}

impl ZarrBoxWriter {
    /// Like [`Self::create`], under [`partial_path`] instead of a per-process name. With
    /// `resume`, a partial volume of the same shape found there is opened as it is (the labels
    /// an interrupted run stored) and `true` returned; otherwise it is started afresh.
    pub fn create_resumable(
        path: &Path,
        shape: [usize; 3],
        spacing_m: [f64; 3],
        chunk: [usize; 3],
        resume: bool,
    ) -> Result<(ZarrBoxWriter, bool)> {
        crate::budget::check_voxels(path, chunk, 4, "Zarr chunk")?;
        let tmp = partial_path(path);
        if resume && tmp.is_dir() {
            let opened = FilesystemStore::new(&tmp)
                .map_err(|e| zerr(&tmp, e))
                .and_then(|st| Array::open(Arc::new(st), "/0").map_err(|e| zerr(&tmp, e)));
            if let Ok(array) = opened {
                let same = array.shape() == shape.map(|d| d as u64).as_slice()
                    && array.data_type() == &data_type::uint32();
                if same {
                    let w = ZarrBoxWriter {
                        path: path.to_path_buf(),
                        tmp,
                        array: Some(array),
                        shape,
                        spacing_m,
                        keep: true,
                    };
                    return Ok((w, true));
                }
            }
        }
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| VolumeError::io(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| VolumeError::io(&tmp, e))?;
        let array = create_array(&tmp, shape, DType::U32, spacing_m, chunk)?;
        let w = ZarrBoxWriter {
            path: path.to_path_buf(),
            tmp,
            array: Some(array),
            shape,
            spacing_m,
            keep: true,
        };
        Ok((w, false))
    }

    /// Whether the temporary folder stays when the writer is dropped unfinished.
    pub fn keep_partial(&mut self, keep: bool) {
        self.keep = keep;
    }

    /// Start the volume that [`Self::finish`] puts at `path`, with chunks of `chunk` voxels.
    pub fn create(
        path: &Path,
        shape: [usize; 3],
        spacing_m: [f64; 3],
        chunk: [usize; 3],
    ) -> Result<ZarrBoxWriter> {
        crate::budget::check_voxels(path, chunk, 4, "Zarr chunk")?;
        let tmp = temp_sibling(path, "tmp");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| VolumeError::io(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| VolumeError::io(&tmp, e))?;
        let array = match create_array(&tmp, shape, DType::U32, spacing_m, chunk) {
            Ok(a) => a,
            Err(e) => {
                let _ = std::fs::remove_dir_all(&tmp);
                return Err(e);
            }
        };
        Ok(ZarrBoxWriter {
            path: path.to_path_buf(),
            tmp,
            array: Some(array),
            shape,
            spacing_m,
            keep: false,
        })
    }

    /// Start again, empty, with chunks of `chunk` voxels.
    pub fn reset(&mut self, chunk: [usize; 3]) -> Result<()> {
        crate::budget::check_voxels(&self.path, chunk, 4, "Zarr chunk")?;
        self.array = None;
        std::fs::remove_dir_all(&self.tmp).map_err(|e| VolumeError::io(&self.tmp, e))?;
        std::fs::create_dir_all(&self.tmp).map_err(|e| VolumeError::io(&self.tmp, e))?;
        self.array = Some(create_array(
            &self.tmp,
            self.shape,
            DType::U32,
            self.spacing_m,
            chunk,
        )?);
        Ok(())
    }

    fn subset(
        &self,
        lo: [usize; 3],
        hi: [usize; 3],
        len: usize,
    ) -> Result<Vec<std::ops::Range<u64>>> {
        let n: usize = (0..3).map(|k| hi[k].saturating_sub(lo[k])).product();
        if (0..3).any(|k| lo[k] >= hi[k] || hi[k] > self.shape[k]) || n != len {
            return Err(VolumeError::invalid(
                "box",
                format!(
                    "box {lo:?}..{hi:?} of {len} voxels does not fit {:?}",
                    self.shape
                ),
            ));
        }
        Ok((0..3).map(|k| lo[k] as u64..hi[k] as u64).collect())
    }

    fn array(&self) -> &Array<FilesystemStore> {
        self.array
            .as_ref()
            .expect("an unfinished writer holds its array")
    }

    /// Store the box `lo..hi` (half-open), C order.
    pub fn write_box(&self, lo: [usize; 3], hi: [usize; 3], data: &[u32]) -> Result<()> {
        let s = self.subset(lo, hi, data.len())?;
        self.array()
            .store_array_subset(&s, data)
            .map_err(|e| zerr(&self.tmp, e))
    }

    /// The box `lo..hi` as last written (0 where nothing was).
    pub fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u32>> {
        let n = (0..3).map(|k| hi[k].saturating_sub(lo[k])).product();
        let s = self.subset(lo, hi, n)?;
        self.array()
            .retrieve_array_subset::<Vec<u32>>(&s)
            .map_err(|e| zerr(&self.tmp, e))
    }

    /// Put the finished volume at its path (replacing an older one only now).
    pub fn finish(mut self) -> Result<()> {
        self.array = None;
        let old = temp_sibling(&self.path, "old");
        let had_old = self.path.exists();
        if had_old {
            std::fs::rename(&self.path, &old).map_err(|e| VolumeError::io(&self.path, e))?;
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|e| VolumeError::io(&self.path, e))?;
        if had_old {
            std::fs::remove_dir_all(&old).map_err(|e| VolumeError::io(&old, e))?;
        }
        Ok(())
    }
}

impl Drop for ZarrBoxWriter {
    fn drop(&mut self) {
        if self.array.is_some() && !self.keep {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}
