//! Headerless raw binary volumes: the user states shape, element type and byte order.

use super::{Endian, RawSpec};
use crate::error::{Result, VolumeError};
use crate::volume::{AnyVolume, Volume};
use crate::voxel::{DType, Voxel};
use std::io::{Read, Write};
use std::path::Path;
use std::sync::Arc;

fn native() -> Endian {
    if cfg!(target_endian = "little") {
        Endian::Little
    } else {
        Endian::Big
    }
}

fn typed<T: Voxel>(path: &Path, spec: &RawSpec, spacing: [f64; 3]) -> Result<Volume<T>> {
    let n: usize = spec.shape.iter().product();
    let f = std::fs::File::open(path).map_err(|e| VolumeError::io(path, e))?;
    if spec.endian == native() && spec.offset % std::mem::align_of::<T>() == 0 {
        // SAFETY: the file is opened read-only; as with every memory map, the caller must not
        // truncate it while the volume lives (documented on `ReadOptions::mmap`).
        let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| VolumeError::io(path, e))?;
        return Volume::from_map(spec.shape, spacing, Arc::new(map), spec.offset);
    }
    // Copied (byte-swapped or misaligned): the copy must fit the memory budget.
    crate::budget::check_voxels(path, spec.shape, spec.dtype.size(), "raw shape")?;
    let mut r = std::io::BufReader::new(f);
    std::io::copy(&mut (&mut r).take(spec.offset as u64), &mut std::io::sink())
        .map_err(|e| VolumeError::io(path, e))?;
    let mut data = vec![T::default(); n];
    r.read_exact(bytemuck::cast_slice_mut(&mut data))
        .map_err(|e| VolumeError::io(path, e))?;
    if spec.endian != native() {
        data.iter_mut().for_each(|v| *v = v.swap_bytes());
    }
    Volume::new(spec.shape, spacing, data)
}

/// Read a raw file. The file size must equal `offset + voxels * element size` exactly: a
/// mismatch almost always means a wrong `--shape` or `--dtype`, which would otherwise give a
/// garbled volume.
pub(crate) fn read_raw(path: &Path, spec: &RawSpec, spacing: [f64; 3]) -> Result<AnyVolume> {
    let n = crate::volume::check_geometry(spec.shape, spacing)?;
    let len = std::fs::metadata(path)
        .map_err(|e| VolumeError::io(path, e))?
        .len();
    // Checked: a declared shape whose byte count wraps around must not match a small file.
    let need = n
        .checked_mul(spec.dtype.size())
        .and_then(|b| b.checked_add(spec.offset))
        .ok_or_else(|| {
            VolumeError::format(
                path,
                format!(
                    "shape {}x{}x{} of {} with a {}-byte header does not fit in 64 bits",
                    spec.shape[0], spec.shape[1], spec.shape[2], spec.dtype, spec.offset
                ),
            )
        })?;
    if len != need as u64 {
        return Err(VolumeError::format(
            path,
            format!(
                "raw file is {len} bytes but shape {}x{}x{} of {} needs {need} bytes{}",
                spec.shape[0],
                spec.shape[1],
                spec.shape[2],
                spec.dtype,
                if spec.offset > 0 {
                    format!(" (with a {}-byte header)", spec.offset)
                } else {
                    String::new()
                }
            ),
        ));
    }
    Ok(match spec.dtype {
        DType::U8 => AnyVolume::U8(typed(path, spec, spacing)?),
        DType::U16 => AnyVolume::U16(typed(path, spec, spacing)?),
        DType::U32 => AnyVolume::U32(typed(path, spec, spacing)?),
        DType::F32 => AnyVolume::F32(typed(path, spec, spacing)?),
    })
}

/// Write the voxels of `v` in the given byte order, no header.
pub(crate) fn write_raw_data<T: Voxel>(
    w: &mut dyn Write,
    v: &Volume<T>,
    endian: Endian,
) -> std::io::Result<()> {
    if endian == native() {
        for z in 0..v.shape()[0] {
            w.write_all(bytemuck::cast_slice(v.slice_z(z)))?;
        }
    } else {
        let mut buf: Vec<T> = Vec::with_capacity(v.shape()[1] * v.shape()[2]);
        for z in 0..v.shape()[0] {
            buf.clear();
            buf.extend(v.slice_z(z).iter().map(|x| x.swap_bytes()));
            w.write_all(bytemuck::cast_slice(&buf))?;
        }
    }
    Ok(())
}
