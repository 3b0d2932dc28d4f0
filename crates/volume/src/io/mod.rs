//! Reading and writing volumes. Formats are recognised by their magic bytes first and by the
//! file extension second, so a misnamed file still opens and a corrupt one is named as such.

mod nifti;
mod nrrd;
mod raw;
pub mod slices;
mod tiff_io;
pub mod zarr;
pub mod zarr_box;

pub use tiff_io::{TiffCompression, TiffPages};

use crate::atomic::{write_atomic, write_atomic_seek};
use crate::error::{Result, VolumeError};
use crate::volume::{AnyVolume, Volume};
use crate::voxel::DType;
use std::io::Read;
use std::path::Path;

/// Byte order of raw files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Endian {
    /// Least significant byte first (x86, most scanners' raw exports).
    #[serde(alias = "le")]
    #[cfg_attr(feature = "clap", value(alias = "le"))]
    Little,
    /// Most significant byte first.
    #[serde(alias = "be")]
    #[cfg_attr(feature = "clap", value(alias = "be"))]
    Big,
}

impl Endian {
    /// `little`/`le` or `big`/`be`, any case.
    pub fn parse(s: &str) -> Option<Endian> {
        match s.to_ascii_lowercase().as_str() {
            "little" | "le" => Some(Endian::Little),
            "big" | "be" => Some(Endian::Big),
            _ => None,
        }
    }
}

/// How to interpret a headerless raw file.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSpec {
    /// [nz, ny, nx] voxels.
    pub shape: [usize; 3],
    /// Element type.
    pub dtype: DType,
    /// Byte order of multi-byte elements.
    pub endian: Endian,
    /// Bytes to skip before the voxels.
    pub offset: usize,
}

/// File formats grainbreak reads (and, except PNG slices, writes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// A multi-page TIFF stack.
    Tiff,
    /// A folder of single-slice TIFF or PNG files, in natural order.
    SliceDir,
    /// One PNG slice.
    Png,
    /// Headerless raw voxels ([`RawSpec`]).
    Raw,
    /// NRRD (raw or gzip payload).
    Nrrd,
    /// NIfTI-1 `.nii`.
    Nifti,
    /// NIfTI-1 gzip-compressed `.nii.gz`.
    NiftiGz,
    /// A Zarr folder (v3, or v2 to read; OME-Zarr voxel size).
    Zarr,
}

/// Options for [`read_volume`].
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    /// Shape/type/byte order for raw files (required for them, ignored otherwise).
    pub raw: Option<RawSpec>,
    /// Voxel size (z, y, x) in metres; overrides what the file says.
    pub voxel_size_m: Option<[f64; 3]>,
}

/// Read `r` to its end after the voxels: a gzip stream checks its CRC-32 and length there (a
/// flipped bit in the payload otherwise passes as changed voxel values), and bytes left after
/// the declared payload mean the header does not describe the file.
pub(crate) fn expect_end(path: &Path, r: &mut dyn std::io::Read, what: &str) -> Result<()> {
    let mut buf = [0u8; 4096];
    let mut extra = 0u64;
    loop {
        match r.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => extra += n as u64,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                return Err(VolumeError::format(
                    path,
                    format!("{what} compressed data is corrupt ({e})"),
                ))
            }
        }
    }
    if extra > 0 {
        return Err(VolumeError::format(
            path,
            format!("{what} file has {extra} bytes after the declared voxel data"),
        ));
    }
    Ok(())
}

/// Where a volume's spacing came from, so commands can warn when it was guessed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SpacingSource {
    /// Read from the file's header.
    File,
    /// Given by the user (`--voxel-size`), replacing the file's.
    Override,
    /// The file carried none: 1 m per voxel placeholder; commands must warn.
    Missing,
}

/// Spacing assigned when a file carries none and no `--voxel-size` is given. One metre makes
/// any physical result absurd at a glance rather than plausibly wrong, and commands warn.
pub const MISSING_SPACING_M: [f64; 3] = [1.0; 3];

fn ext_lower(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if name.ends_with(".nii.gz") {
        return "nii.gz".into();
    }
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Detect the format of `path` from its magic bytes, then its extension.
pub fn detect_format(path: &Path, raw: bool) -> Result<Format> {
    let meta = std::fs::metadata(path).map_err(|e| VolumeError::io(path, e))?;
    if meta.is_dir() {
        if zarr::is_zarr(path) {
            return Ok(Format::Zarr);
        }
        return Ok(Format::SliceDir);
    }
    if raw {
        return Ok(Format::Raw);
    }
    let mut head = [0u8; 348];
    let n = {
        let mut f = std::fs::File::open(path).map_err(|e| VolumeError::io(path, e))?;
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) => return Err(VolumeError::io(path, e)),
            }
        }
        n
    };
    let h = &head[..n];
    if n == 0 {
        return Err(VolumeError::format(path, "file is empty"));
    }
    if h.starts_with(b"II*\0")
        || h.starts_with(b"MM\0*")
        || h.starts_with(b"II+\0")
        || h.starts_with(b"MM\0+")
    {
        return Ok(Format::Tiff);
    }
    if h.starts_with(b"NRRD000") {
        return Ok(Format::Nrrd);
    }
    if h.starts_with(b"\x89PNG") {
        return Ok(Format::Png);
    }
    if n == 348 && (&h[344..347] == b"n+1" || &h[344..347] == b"ni1") {
        return Ok(Format::Nifti);
    }
    if h.starts_with(&[0x1f, 0x8b]) {
        let e = ext_lower(path);
        if e == "nii.gz" || e == "gz" {
            return Ok(Format::NiftiGz);
        }
        return Err(VolumeError::unsupported(
            path,
            "gzip file that is not .nii.gz",
        ));
    }
    match ext_lower(path).as_str() {
        "raw" | "bin" | "vol" => Err(VolumeError::invalid("format", format!(
            "{}: raw file: give --shape ZxYxX --dtype u8|u16|f32 [--endian little|big]",
            path.display()
        ))),
        "tif" | "tiff" | "nrrd" | "nii" | "png" => Err(VolumeError::format(
            path,
            "file has a known extension but not that format's signature: it is corrupt or misnamed",
        )),
        _ => Err(VolumeError::unsupported(
            path,
            "unknown format (supported: TIFF, slice directory, NRRD, NIfTI, PNG, raw with --shape/--dtype)",
        )),
    }
}

/// Read a volume and report where its spacing came from.
pub fn read_volume_with_source(
    path: &Path,
    opts: &ReadOptions,
) -> Result<(AnyVolume, SpacingSource)> {
    let fmt = detect_format(path, opts.raw.is_some())?;
    let (mut v, spacing) = match fmt {
        Format::Tiff => tiff_io::read_tiff(path)?,
        Format::SliceDir => slices::read_slice_dir(path)?,
        Format::Png => (slices::read_png(path)?, None),
        Format::Nrrd => nrrd::read_nrrd(path)?,
        Format::Nifti => nifti::read_nifti(path, false)?,
        Format::NiftiGz => nifti::read_nifti(path, true)?,
        Format::Zarr => zarr::read_zarr(path)?,
        Format::Raw => {
            let spec = opts.raw.as_ref().expect("raw spec checked");
            (
                raw::read_raw(path, spec, opts.voxel_size_m.unwrap_or(MISSING_SPACING_M))?,
                None,
            )
        }
    };
    let source = if let Some(s) = opts.voxel_size_m {
        v.set_spacing(s)?;
        SpacingSource::Override
    } else if let Some(s) = spacing {
        // The same bounds as --voxel-size: a header saying 1e297 m (or 1e-30 m) is wrong, and
        // every physical number would silently inherit it.
        if s.iter()
            .any(|x| !crate::units::VOXEL_SIZE_RANGE_M.contains(x))
        {
            return Err(VolumeError::format(
                path,
                format!(
                    "the file declares a voxel size of {s:?} m, outside 0.1 nm to 1 m: the \
                     header is wrong; pass --voxel-size (e.g. 20um) to override it"
                ),
            ));
        }
        v.set_spacing(s)?;
        SpacingSource::File
    } else {
        v.set_spacing(MISSING_SPACING_M)?;
        SpacingSource::Missing
    };
    Ok((v, source))
}

/// Read a volume from any supported format (see [`Format`]).
pub fn read_volume(path: &Path, opts: &ReadOptions) -> Result<AnyVolume> {
    read_volume_with_source(path, opts).map(|(v, _)| v)
}

/// Output format chosen from a file name.
pub fn output_format(path: &Path) -> Result<Format> {
    match ext_lower(path).as_str() {
        "tif" | "tiff" => Ok(Format::Tiff),
        "nrrd" => Ok(Format::Nrrd),
        "nii" => Ok(Format::Nifti),
        "nii.gz" => Ok(Format::NiftiGz),
        "raw" | "bin" => Ok(Format::Raw),
        "zarr" => Ok(Format::Zarr),
        e => Err(VolumeError::invalid(
            "format",
            format!(
                "{}: cannot write `.{e}` files (use .tif, .nrrd, .nii, .nii.gz, .raw or .zarr)",
                path.display()
            ),
        )),
    }
}

/// Options for [`write_volume_with`].
#[derive(Clone, Copy, Debug, Default)]
pub struct WriteOptions {
    /// Compression of TIFF output.
    pub tiff_compression: TiffCompression,
    /// NRRD payload gzip-compressed (default true).
    pub nrrd_raw: bool,
    /// Byte order of raw output (default little-endian).
    pub raw_endian: Option<Endian>,
}

/// Write a volume atomically; the format follows the extension.
pub fn write_volume(path: &Path, v: &AnyVolume) -> Result<()> {
    write_volume_with(path, v, &WriteOptions::default())
}

/// Write a volume atomically with explicit [`WriteOptions`]; the format follows the extension.
pub fn write_volume_with(path: &Path, v: &AnyVolume, o: &WriteOptions) -> Result<()> {
    match output_format(path)? {
        Format::Tiff => write_atomic_seek(path, |w| {
            tiff_io::write_tiff_to(w, v, o.tiff_compression).map_err(|e| match e {
                tiff::TiffError::IoError(io) => io,
                e => std::io::Error::other(e.to_string()),
            })
        }),
        Format::Nrrd => write_atomic(path, |w| nrrd::write_nrrd(w, v, !o.nrrd_raw)),
        Format::Nifti => write_atomic(path, |w| nifti::write_nifti(w, v, false)),
        Format::NiftiGz => write_atomic(path, |w| nifti::write_nifti(w, v, true)),
        Format::Raw => {
            let e = o.raw_endian.unwrap_or(Endian::Little);
            write_atomic(
                path,
                |w| crate::volume::each!(v, x => raw::write_raw_data(w, x, e)),
            )
        }
        Format::Zarr => zarr::write_zarr(path, v),
        Format::SliceDir | Format::Png => unreachable!("not an output format"),
    }
}

/// Write a u32 label volume (TIFF or NRRD keep the type and spacing).
pub fn write_labels(path: &Path, labels: &Volume<u32>) -> Result<()> {
    write_volume_with(
        path,
        &AnyVolume::U32(labels.clone()),
        &WriteOptions {
            tiff_compression: TiffCompression::Deflate,
            ..Default::default()
        },
    )
}

/// Read raw tiff bytes (fixtures, tests).
pub fn read_tiff_bytes(bytes: Vec<u8>) -> Result<AnyVolume> {
    tiff_io::read_tiff_bytes(Path::new("<memory>"), bytes).map(|(v, _)| v)
}
