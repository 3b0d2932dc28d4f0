//! NIfTI-1 single-file volumes (`.nii`, `.nii.gz`). The 348-byte header is read directly: only
//! dim, datatype, pixdim, vox_offset, the scaling fields, xyzt_units and the qform/sform
//! offsets matter for CT.
//!
//! Spacing unit from xyzt_units (metre, mm, um); unknown units are taken as mm, the NIfTI
//! world convention.
//!
//! Axes: grainbreak stores (z, y, x) with x fastest; NIfTI's dim[1] (index i) is the fastest
//! varying one, so NIfTI i = x, j = y, k = z, pixdim[1..=3] = (dx, dy, dz) and the data bytes
//! need no reordering. The written voxel-to-world map is that diagonal with the volume's origin
//! as offset (qform and sform both, code 1), so viewers that honour either (ITK-SNAP, 3D
//! Slicer, nibabel, FSL) place and scale the volume as grainbreak does.

use crate::error::{Result, VolumeError};
use crate::volume::{each, AnyVolume, Volume};
use crate::voxel::{DType, Voxel};
use std::io::{Read, Write};
use std::path::Path;

fn rd_i16(b: &[u8], o: usize, be: bool) -> i16 {
    let a = [b[o], b[o + 1]];
    if be {
        i16::from_be_bytes(a)
    } else {
        i16::from_le_bytes(a)
    }
}
fn rd_i32(b: &[u8], o: usize, be: bool) -> i32 {
    let a = [b[o], b[o + 1], b[o + 2], b[o + 3]];
    if be {
        i32::from_be_bytes(a)
    } else {
        i32::from_le_bytes(a)
    }
}
fn rd_f32(b: &[u8], o: usize, be: bool) -> f32 {
    f32::from_bits(rd_i32(b, o, be) as u32)
}

pub(crate) fn read_nifti(path: &Path, gz: bool) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    let f = std::fs::File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let mut r: Box<dyn Read> = if gz {
        Box::new(flate2::read::MultiGzDecoder::new(std::io::BufReader::new(
            f,
        )))
    } else {
        Box::new(std::io::BufReader::new(f))
    };
    let trunc = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            VolumeError::format(path, "NIfTI file is truncated")
        } else {
            VolumeError::format(path, format!("NIfTI file unreadable: {e}"))
        }
    };
    let mut h = [0u8; 348];
    r.read_exact(&mut h).map_err(trunc)?;
    let be = match (
        i32::from_le_bytes([h[0], h[1], h[2], h[3]]),
        i32::from_be_bytes([h[0], h[1], h[2], h[3]]),
    ) {
        (348, _) => false,
        (_, 348) => true,
        _ => {
            return Err(VolumeError::format(
                path,
                "not a NIfTI-1 file (sizeof_hdr is not 348)",
            ))
        }
    };
    if &h[344..347] != b"n+1" {
        return Err(VolumeError::unsupported(
            path,
            "NIfTI header/image pairs (.hdr/.img); only single-file .nii",
        ));
    }
    let ndim = rd_i16(&h, 40, be);
    if !(2..=4).contains(&ndim) {
        return Err(VolumeError::unsupported(
            path,
            format!("NIfTI with {ndim} dimensions"),
        ));
    }
    let dims: Vec<i64> = (1..=ndim as usize)
        .map(|i| rd_i16(&h, 40 + 2 * i, be) as i64)
        .collect();
    if dims.iter().any(|&d| d < 1) || (ndim == 4 && dims[3] != 1) {
        return Err(VolumeError::unsupported(
            path,
            format!("NIfTI dims {dims:?}: only one 3D volume"),
        ));
    }
    let (nx, ny, nz) = (
        dims[0] as usize,
        dims[1] as usize,
        if ndim >= 3 { dims[2] as usize } else { 1 },
    );
    let datatype = rd_i16(&h, 70, be);
    let dtype = match datatype {
        2 => DType::U8,
        512 => DType::U16,
        768 => DType::U32,
        16 => DType::F32,
        t => {
            return Err(VolumeError::unsupported(
                path,
                format!(
                "NIfTI datatype code {t} (supported: 2 uint8, 512 uint16, 768 uint32, 16 float32)"
            ),
            ))
        }
    };
    let pix = [rd_f32(&h, 80, be), rd_f32(&h, 84, be), rd_f32(&h, 88, be)];
    let unit = match h[123] & 7 {
        1 => 1.0,
        2 => 1e-3,
        3 => 1e-6,
        _ => 1e-3,
    };
    // Kept as written, even zero, negative or NaN: read_volume_with_source refuses a spacing
    // outside 0.1 nm to 1 m with a message naming --voxel-size (a silent fallback to "missing"
    // hid a broken header). The volume itself is built with a placeholder until then.
    let spacing = Some([
        pix[2] as f64 * unit,
        pix[1] as f64 * unit,
        pix[0] as f64 * unit,
    ]);
    let vox_offset = rd_f32(&h, 108, be);
    if vox_offset.is_nan() || vox_offset < 348.0 || vox_offset.fract() != 0.0 {
        return Err(VolumeError::format(
            path,
            format!("bad vox_offset {vox_offset}"),
        ));
    }
    let shape = [nz, ny, nx];
    // Declared sizes are checked before anything is allocated or skipped (crate::budget).
    let need = crate::budget::check_voxels(path, shape, dtype.size(), "NIfTI header")?;
    if !gz {
        let len = std::fs::metadata(path)
            .map_err(|e| VolumeError::io(path, e))?
            .len();
        if vox_offset as f64 > len as f64 {
            return Err(VolumeError::format(
                path,
                format!("vox_offset {vox_offset} is past the end of the {len}-byte file"),
            ));
        }
        crate::budget::check_in_file(path, vox_offset as u64, need, len, "NIfTI header")?;
    } else if vox_offset as f64 > crate::budget::memory_limit() as f64 {
        return Err(VolumeError::format(
            path,
            format!("vox_offset {vox_offset} is implausibly large"),
        ));
    }
    let skip = vox_offset as u64 - 348;
    let skipped = std::io::copy(&mut (&mut r).take(skip), &mut std::io::sink()).map_err(trunc)?;
    if skipped != skip {
        return Err(VolumeError::format(path, "NIfTI file is truncated"));
    }
    let slope = rd_f32(&h, 112, be);
    let inter = rd_f32(&h, 116, be);
    // nibabel's reading: a zero or non-finite slope means "no scaling"; a valid slope with a
    // non-finite intercept would make every voxel NaN, so it is an error.
    let scaled = slope.is_finite() && slope != 0.0 && (slope != 1.0 || inter != 0.0);
    if scaled && !inter.is_finite() {
        return Err(VolumeError::format(
            path,
            format!("scl_inter is {inter} with scl_slope {slope}: every voxel would be NaN"),
        ));
    }
    let sp = spacing
        .filter(|s| s.iter().all(|x| x.is_finite() && *x > 0.0))
        .unwrap_or([1.0; 3]);
    fn load<T: Voxel>(
        r: &mut dyn Read,
        shape: [usize; 3],
        sp: [f64; 3],
        be: bool,
    ) -> std::io::Result<Volume<T>> {
        let n: usize = shape.iter().product();
        let mut data = vec![T::default(); n];
        r.read_exact(bytemuck::cast_slice_mut(&mut data))?;
        if be == cfg!(target_endian = "little") {
            data.iter_mut().for_each(|v| *v = v.swap_bytes());
        }
        Ok(Volume::new(shape, sp, data).expect("shape checked"))
    }
    crate::volume::check_geometry(shape, sp)?;
    let v = match dtype {
        DType::U8 => AnyVolume::U8(load(&mut r, shape, sp, be).map_err(trunc)?),
        DType::U16 => AnyVolume::U16(load(&mut r, shape, sp, be).map_err(trunc)?),
        DType::U32 => AnyVolume::U32(load(&mut r, shape, sp, be).map_err(trunc)?),
        DType::F32 => AnyVolume::F32(load(&mut r, shape, sp, be).map_err(trunc)?),
    };
    // A .nii.gz is read to its end so that the gzip trailer (CRC-32 and length) is checked;
    // an uncompressed .nii may carry padding after the voxels, which is allowed.
    if gz {
        crate::io::expect_end(path, &mut r, "NIfTI")?;
    }
    // Stored values are scaled by scl_slope/scl_inter; apply them so grey values mean what the
    // writer meant (the result is float, as nibabel does).
    let v = if scaled {
        let f = v.to_f32().map(|x| x * slope + inter);
        if let Some(x) = f.data().iter().find(|x| !x.is_finite()) {
            return Err(VolumeError::format(
                path,
                format!("scaling by scl_slope {slope}, scl_inter {inter} gives {x}: outside f32"),
            ));
        }
        AnyVolume::F32(f)
    } else {
        v
    };
    let mut v = v;
    if let Some(o) = aligned_origin(&h, be, unit) {
        v.set_origin(o);
    }
    Ok((v, spacing))
}

/// Header offsets of the orientation fields (NIfTI-1: qform_code, sform_code, quatern_b..d,
/// qoffset_x..z, srow_x..z).
const QFORM_CODE: usize = 252;
const SFORM_CODE: usize = 254;
const QUATERN_B: usize = 256;
const QOFFSET_X: usize = 268;
const SROW_X: usize = 280;

/// The world position of voxel (0, 0, 0) as grainbreak's origin (z, y, x) in metres, when the
/// file's voxel-to-world map is axis-aligned with grainbreak's axes (i = x, j = y, k = z, no
/// flip or rotation): from the sform when its code is set, else from the qform. For any other
/// map the offsets are positions along rotated or flipped world axes, which an (z, y, x)
/// origin cannot express, so the origin stays zero. Spacing is always pixdim (the NIfTI voxel
/// size, which the qform uses by definition).
fn aligned_origin(h: &[u8], be: bool, unit: f64) -> Option<[f64; 3]> {
    let finite = |a: &[f32]| a.iter().all(|x| x.is_finite());
    if rd_i16(h, SFORM_CODE, be) > 0 {
        let row = |r: usize| -> [f32; 4] {
            std::array::from_fn(|c| rd_f32(h, SROW_X + 16 * r + 4 * c, be))
        };
        let m = [row(0), row(1), row(2)];
        if !m.iter().all(|r| finite(r)) {
            return None;
        }
        // Aligned: positive diagonal, off-diagonal terms below 1e-6 of the largest step
        // (float32 rounding of a computed identity rotation).
        let scale = (0..3).map(|i| m[i][i].abs()).fold(0f32, f32::max);
        let aligned = (0..3)
            .all(|i| m[i][i] > 0.0 && (0..3).all(|j| i == j || m[i][j].abs() <= 1e-6 * scale));
        return aligned.then(|| [m[2][3], m[1][3], m[0][3]].map(|x| x as f64 * unit));
    }
    if rd_i16(h, QFORM_CODE, be) > 0 {
        let q: [f32; 3] = std::array::from_fn(|i| rd_f32(h, QUATERN_B + 4 * i, be));
        let off: [f32; 3] = std::array::from_fn(|i| rd_f32(h, QOFFSET_X + 4 * i, be));
        // qfac = pixdim[0]; -1 flips k, and NIfTI reads 0 as 1.
        let qfac = rd_f32(h, 76, be);
        if !finite(&q) || !finite(&off) || q.iter().any(|&b| b.abs() > 1e-6) || qfac < 0.0 {
            return None;
        }
        return Some([off[2], off[1], off[0]].map(|x| x as f64 * unit));
    }
    None
}

pub(crate) fn write_nifti(w: &mut dyn Write, v: &AnyVolume, gz: bool) -> std::io::Result<()> {
    let [nz, ny, nx] = v.shape();
    let sp = v.spacing_m();
    let mut h = [0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    let dims: [i16; 8] = [3, nx as i16, ny as i16, nz as i16, 1, 1, 1, 1];
    if [nx, ny, nz].iter().any(|&n| n > i16::MAX as usize) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "NIfTI-1 dimensions are limited to 32767",
        ));
    }
    for (i, d) in dims.iter().enumerate() {
        h[40 + 2 * i..42 + 2 * i].copy_from_slice(&d.to_le_bytes());
    }
    let (code, bits): (i16, i16) = match v.dtype() {
        DType::U8 => (2, 8),
        DType::U16 => (512, 16),
        DType::U32 => (768, 32),
        DType::F32 => (16, 32),
    };
    h[70..72].copy_from_slice(&code.to_le_bytes());
    h[72..74].copy_from_slice(&bits.to_le_bytes());
    // pixdim in micrometres (xyzt_units = 3).
    let pixdim = [
        1.0f32,
        (sp[2] * 1e6) as f32,
        (sp[1] * 1e6) as f32,
        (sp[0] * 1e6) as f32,
        1.0,
        0.0,
        0.0,
        0.0,
    ];
    for (i, p) in pixdim.iter().enumerate() {
        h[76 + 4 * i..80 + 4 * i].copy_from_slice(&p.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[112..116].copy_from_slice(&1f32.to_le_bytes());
    h[123] = 3;
    // Voxel-to-world map in the same micrometres: i = x, j = y, k = z (see the module
    // comment), diagonal pixdim with the origin as offset. qform: identity rotation
    // (quatern b = c = d = 0, qfac = pixdim[0] = 1) and qoffset = origin; sform: the same map
    // written out. Code 1 (scanner) for both, so readers that prefer either agree.
    let o = v.origin_m();
    let off = [
        (o[2] * 1e6) as f32,
        (o[1] * 1e6) as f32,
        (o[0] * 1e6) as f32,
    ];
    h[QFORM_CODE..QFORM_CODE + 2].copy_from_slice(&1i16.to_le_bytes());
    h[SFORM_CODE..SFORM_CODE + 2].copy_from_slice(&1i16.to_le_bytes());
    for (i, x) in off.iter().enumerate() {
        h[QOFFSET_X + 4 * i..QOFFSET_X + 4 * i + 4].copy_from_slice(&x.to_le_bytes());
    }
    for r in 0..3 {
        let mut row = [0f32; 4];
        row[r] = pixdim[r + 1];
        row[3] = off[r];
        for (c, x) in row.iter().enumerate() {
            let at = SROW_X + 16 * r + 4 * c;
            h[at..at + 4].copy_from_slice(&x.to_le_bytes());
        }
    }
    h[344..348].copy_from_slice(b"n+1\0");
    let write_all = |w: &mut dyn Write| -> std::io::Result<()> {
        w.write_all(&h)?;
        each!(v, x => super::raw::write_raw_data(w, x, super::Endian::Little))
    };
    if gz {
        let mut g = flate2::write::GzEncoder::new(w, flate2::Compression::fast());
        write_all(&mut g)?;
        g.finish()?;
        Ok(())
    } else {
        write_all(w)
    }
}
