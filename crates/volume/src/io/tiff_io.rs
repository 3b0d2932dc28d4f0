//! Multi-page TIFF stacks (one z-slice per page), read and written with the `tiff` crate.
//!
//! Spacing is read from ImageJ metadata (`spacing=` and `unit=` in the ImageDescription, and
//! X/YResolution in pixels per unit), which is what Fiji, tifffile(imagej=True) and most CT
//! software write, or from X/YResolution with an inch/cm ResolutionUnit. It is written the
//! ImageJ way, so Fiji and tifffile read the voxel size back.

use crate::error::{Result, VolumeError};
use crate::volume::{each, AnyVolume, Volume};
use crate::voxel::{DType, Voxel};
use std::io::{BufReader, Cursor, Read, Seek};
use std::path::Path;
use tiff::decoder::{ifd::Value, Decoder, Limits};
use tiff::tags::Tag;
use tiff::ColorType;

/// Compression used when writing TIFF stacks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum TiffCompression {
    /// Uncompressed.
    #[default]
    None,
    /// LZW.
    Lzw,
    /// Deflate (zlib).
    Deflate,
}

fn tiff_err(path: &Path, e: tiff::TiffError) -> VolumeError {
    match e {
        tiff::TiffError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            VolumeError::format(path, "TIFF file is truncated (unexpected end of file)")
        }
        tiff::TiffError::UnsupportedError(u) => {
            VolumeError::unsupported(path, format!("TIFF: {u}"))
        }
        e => VolumeError::format(path, format!("corrupt or unreadable TIFF: {e}")),
    }
}

struct PageInfo {
    width: u32,
    height: u32,
    dtype: DType,
}

fn page_info<R: Read + Seek>(path: &Path, d: &mut Decoder<R>, page: usize) -> Result<PageInfo> {
    let (width, height) = d.dimensions().map_err(|e| tiff_err(path, e))?;
    let ct = d.colortype().map_err(|e| tiff_err(path, e))?;
    let bits = match ct {
        ColorType::Gray(b) => b,
        other => {
            return Err(VolumeError::unsupported(
                path,
                format!(
                    "page {page}: colour type {other:?}; CT stacks must be single-channel grey"
                ),
            ))
        }
    };
    let fmt = d
        .find_tag_unsigned::<u16>(Tag::SampleFormat)
        .map_err(|e| tiff_err(path, e))?
        .unwrap_or(1);
    let dtype = match (bits, fmt) {
        (8, 1) => DType::U8,
        (16, 1) => DType::U16,
        (32, 1) => DType::U32,
        (32, 3) => DType::F32,
        (b, f) => {
            let kind = match f {
                1 => "unsigned integer",
                2 => "signed integer",
                3 => "float",
                _ => "unknown",
            };
            return Err(VolumeError::unsupported(
                path,
                format!("page {page}: {b}-bit {kind} samples (supported: 8/16/32-bit unsigned, 32-bit float)"),
            ));
        }
    };
    // Uncompressed pages must hold their declared bytes: with StripByteCounts short of
    // width x height x sample size the decoder read what the counts say and returned the
    // page anyway (part of it then is not the file's data).
    let compression = d
        .find_tag_unsigned::<u16>(Tag::Compression)
        .map_err(|e| tiff_err(path, e))?
        .unwrap_or(1);
    if compression == 1 {
        if let Some(counts) = d
            .find_tag_unsigned_vec::<u64>(Tag::StripByteCounts)
            .map_err(|e| tiff_err(path, e))?
        {
            let have: u64 = counts.iter().fold(0u64, |a, &c| a.saturating_add(c));
            let need = (width as u64) * (height as u64) * dtype.size() as u64;
            if have < need {
                return Err(VolumeError::format(
                    path,
                    format!(
                        "page {page}: strips hold {have} bytes, an uncompressed {width}x{height} \
                         page needs {need}: truncated or corrupt"
                    ),
                ));
            }
        }
    }
    Ok(PageInfo {
        width,
        height,
        dtype,
    })
}

fn unit_to_m(unit: &str) -> Option<f64> {
    match unit.trim().trim_matches('"').to_ascii_lowercase().as_str() {
        "micron" | "microns" | "um" | "µm" | "\\u00b5m" | "micrometer" | "micrometre" => {
            Some(1e-6)
        }
        "mm" | "millimeter" | "millimetre" => Some(1e-3),
        "nm" | "nanometer" | "nanometre" => Some(1e-9),
        "cm" => Some(1e-2),
        "m" | "meter" | "metre" => Some(1.0),
        _ => None,
    }
}

fn rational(v: Value) -> Option<f64> {
    match v {
        Value::Rational(n, d) if d != 0 && n != 0 => Some(n as f64 / d as f64),
        Value::List(mut l) if !l.is_empty() => rational(l.remove(0)),
        Value::Float(f) if f > 0.0 => Some(f as f64),
        Value::Double(f) if f > 0.0 => Some(f),
        _ => None,
    }
}

/// Spacing (z, y, x) in metres from the first page's tags, if the file carries it.
fn read_spacing<R: Read + Seek>(d: &mut Decoder<R>) -> Option<[f64; 3]> {
    let desc = d.get_tag_ascii_string(Tag::ImageDescription).ok();
    let xres = d
        .find_tag(Tag::XResolution)
        .ok()
        .flatten()
        .and_then(rational);
    let yres = d
        .find_tag(Tag::YResolution)
        .ok()
        .flatten()
        .and_then(rational);
    let res_unit = d
        .find_tag_unsigned::<u16>(Tag::ResolutionUnit)
        .ok()
        .flatten()
        .unwrap_or(2);
    let mut unit_m = None;
    let mut z_spacing = None;
    if let Some(desc) = desc.as_deref().filter(|s| s.starts_with("ImageJ=")) {
        for line in desc.lines() {
            if let Some((k, v)) = line.split_once('=') {
                match k.trim() {
                    "unit" => unit_m = unit_to_m(v),
                    // Kept as written, even negative or unparsable (NaN): the caller's bounds
                    // check then refuses it, where replacing it by the in-plane spacing would
                    // give a plausible but wrong z size.
                    "spacing" => z_spacing = Some(v.trim().parse::<f64>().unwrap_or(f64::NAN)),
                    _ => {}
                }
            }
        }
    }
    let per_unit = match (unit_m, res_unit) {
        (Some(u), _) => u,
        (None, 2) if desc.as_deref().is_some_and(|s| s.starts_with("ImageJ=")) => return None,
        (None, 2) => {
            // An inch resolution on a CT stack is usually a default 72 dpi from an image editor,
            // which would make voxels 0.35 mm: do not trust it.
            if xres.is_some_and(|r| {
                (r - 72.0).abs() < 1e-9 || (r - 96.0).abs() < 1e-9 || (r - 300.0).abs() < 1e-9
            }) {
                return None;
            }
            0.0254
        }
        (None, 3) => 0.01,
        _ => return None,
    };
    let x = xres.map(|r| per_unit / r)?;
    let y = yres.map(|r| per_unit / r).unwrap_or(x);
    let z = z_spacing.map(|s| s * per_unit).unwrap_or(x);
    Some([z, y, x])
}

fn decode_into<T: Voxel, R: Read + Seek>(
    path: &Path,
    d: &mut Decoder<R>,
    pages: usize,
    w: usize,
    h: usize,
) -> Result<Vec<T>> {
    let plane = w * h;
    let mut data: Vec<T> = vec![T::default(); plane * pages];
    for (p, chunk) in data.chunks_mut(plane).enumerate() {
        if p > 0 {
            d.seek_to_image(p).map_err(|e| tiff_err(path, e))?;
        }
        d.read_image_bytes(bytemuck::cast_slice_mut(chunk))
            .map_err(|e| tiff_err(path, e))?;
    }
    Ok(data)
}

/// The decoder's limits: one page's buffer within the memory budget, and tag values (strip
/// tables, descriptions) up to 64 MiB. A flipped byte in a tag's count otherwise makes the
/// decoder allocate what the count says (53 GB for an XResolution of 1677721601 values).
fn tiff_limits() -> Limits {
    let budget = usize::try_from(crate::budget::memory_limit()).unwrap_or(usize::MAX);
    let mut l = Limits::default();
    l.decoding_buffer_size = budget;
    l.intermediate_buffer_size = budget.min(1 << 30);
    l.ifd_value_size = 64 << 20;
    l
}

/// Read a multi-page TIFF stack from a reader (used for single files and slice directories).
pub(crate) fn read_tiff_from<R: Read + Seek>(
    path: &Path,
    r: R,
) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    let mut d = Decoder::new(r)
        .map_err(|e| tiff_err(path, e))?
        .with_limits(tiff_limits());
    let first = page_info(path, &mut d, 0)?;
    let spacing = read_spacing(&mut d);
    let mut pages = 1usize;
    while d.more_images() {
        d.next_image().map_err(|e| tiff_err(path, e))?;
        let info = page_info(path, &mut d, pages)?;
        if (info.width, info.height) != (first.width, first.height) || info.dtype != first.dtype {
            return Err(VolumeError::format(
                path,
                format!(
                    "page {pages} is {}x{} {} but page 0 is {}x{} {}: all pages of a stack must match",
                    info.width, info.height, info.dtype, first.width, first.height, first.dtype
                ),
            ));
        }
        pages += 1;
    }
    d.seek_to_image(0).map_err(|e| tiff_err(path, e))?;
    let (w, h) = (first.width as usize, first.height as usize);
    let shape = [pages, h, w];
    // Pages may all point at one small strip (a 2.5 MB file can declare 84 GB): the stack's
    // size is checked against the budget before the buffer is allocated.
    crate::budget::check_voxels(path, shape, first.dtype.size(), "TIFF stack")?;
    let sp = spacing
        .filter(|s| s.iter().all(|x| x.is_finite() && *x > 0.0))
        .unwrap_or([1.0; 3]);
    let vol = match first.dtype {
        DType::U8 => AnyVolume::U8(Volume::new(
            shape,
            sp,
            decode_into(path, &mut d, pages, w, h)?,
        )?),
        DType::U16 => AnyVolume::U16(Volume::new(
            shape,
            sp,
            decode_into(path, &mut d, pages, w, h)?,
        )?),
        DType::U32 => AnyVolume::U32(Volume::new(
            shape,
            sp,
            decode_into(path, &mut d, pages, w, h)?,
        )?),
        DType::F32 => AnyVolume::F32(Volume::new(
            shape,
            sp,
            decode_into(path, &mut d, pages, w, h)?,
        )?),
    };
    Ok((vol, spacing))
}

pub(crate) fn read_tiff(path: &Path) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    let f = std::fs::File::open(path).map_err(|e| VolumeError::io(path, e))?;
    read_tiff_from(path, BufReader::with_capacity(1 << 20, f))
}

pub(crate) fn read_tiff_bytes(
    path: &Path,
    bytes: Vec<u8>,
) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    read_tiff_from(path, Cursor::new(bytes))
}

fn imagej_description(shape: [usize; 3], spacing_m: [f64; 3], dtype: DType) -> String {
    let mut s = format!(
        "ImageJ=1.11a\nimages={}\nslices={}\nunit=micron\nspacing={}\nloop=false\n",
        shape[0],
        shape[0],
        spacing_m[0] * 1e6
    );
    if dtype == DType::U32 {
        s.push_str("grainbreak=labels\n");
    }
    s
}

fn to_rational(pixels_per_um: f64) -> tiff::encoder::Rational {
    // 1e6 denominator keeps six significant digits for voxels from nm to mm.
    let d = 1_000_000u32;
    let n = (pixels_per_um * d as f64)
        .round()
        .clamp(1.0, u32::MAX as f64) as u32;
    tiff::encoder::Rational { n, d }
}

fn write_pages<C, W, K>(
    enc: &mut tiff::encoder::TiffEncoder<W, K>,
    v: &Volume<C::Inner>,
) -> tiff::TiffResult<()>
where
    C: tiff::encoder::colortype::ColorType,
    C::Inner: Voxel,
    [C::Inner]: tiff::encoder::TiffValue,
    W: std::io::Write + Seek,
    K: tiff::encoder::TiffKind,
{
    let [nz, ny, nx] = v.shape();
    let sp = v.spacing_m();
    let desc = imagej_description(v.shape(), sp, v.dtype());
    for z in 0..nz {
        let mut img = enc.new_image::<C>(nx as u32, ny as u32)?;
        img.resolution_unit(tiff::tags::ResolutionUnit::None);
        img.x_resolution(to_rational(1e-6 / sp[2]));
        img.y_resolution(to_rational(1e-6 / sp[1]));
        if z == 0 {
            img.encoder()
                .write_tag(Tag::ImageDescription, desc.as_str())?;
        }
        img.write_data(v.slice_z(z))?;
    }
    Ok(())
}

/// Encode a volume as a multi-page TIFF into memory-backed or file-backed writer.
pub(crate) fn write_tiff_to<W: std::io::Write + Seek>(
    w: W,
    v: &AnyVolume,
    compression: TiffCompression,
) -> tiff::TiffResult<()> {
    use tiff::encoder::colortype::{Gray16, Gray32, Gray32Float, Gray8};
    let c = match compression {
        TiffCompression::None => tiff::encoder::Compression::Uncompressed,
        TiffCompression::Lzw => tiff::encoder::Compression::Lzw,
        TiffCompression::Deflate => {
            tiff::encoder::Compression::Deflate(tiff::encoder::DeflateLevel::Fast)
        }
    };
    // Classic TIFF offsets are 32-bit: stacks near 4 GiB go out as BigTIFF (tifffile, Fiji
    // and this reader all read it).
    if nbytes(v) > 3_900_000_000 {
        let mut enc = tiff::encoder::TiffEncoder::new_big(w)?.with_compression(c);
        match v {
            AnyVolume::U8(v) => write_pages::<Gray8, _, _>(&mut enc, v),
            AnyVolume::U16(v) => write_pages::<Gray16, _, _>(&mut enc, v),
            AnyVolume::U32(v) => write_pages::<Gray32, _, _>(&mut enc, v),
            AnyVolume::F32(v) => write_pages::<Gray32Float, _, _>(&mut enc, v),
        }
    } else {
        let mut enc = tiff::encoder::TiffEncoder::new(w)?.with_compression(c);
        match v {
            AnyVolume::U8(v) => write_pages::<Gray8, _, _>(&mut enc, v),
            AnyVolume::U16(v) => write_pages::<Gray16, _, _>(&mut enc, v),
            AnyVolume::U32(v) => write_pages::<Gray32, _, _>(&mut enc, v),
            AnyVolume::F32(v) => write_pages::<Gray32Float, _, _>(&mut enc, v),
        }
    }
}

/// Estimated encoded size, used to decide whether the standard 4 GiB TIFF limit is hit.
pub(crate) fn nbytes(v: &AnyVolume) -> usize {
    each!(v, x => x.len() * x.dtype().size())
}

/// A multi-page TIFF read a slab of pages at a time (for [`crate::io::zarr`]'s streaming
/// write): the stack's shape, type and spacing from its pages' headers, then pages on demand.
pub struct TiffPages {
    path: std::path::PathBuf,
    d: Decoder<BufReader<std::fs::File>>,
    /// [pages, height, width].
    pub shape: [usize; 3],
    /// Element type of every page.
    pub dtype: DType,
    /// Voxel size (z, y, x), m, when the file records one.
    pub spacing: Option<[f64; 3]>,
}

impl TiffPages {
    /// Opens a stack and checks that every page has the same size and type.
    pub fn open(path: &Path) -> Result<TiffPages> {
        let f = std::fs::File::open(path).map_err(|e| VolumeError::io(path, e))?;
        let mut d = Decoder::new(BufReader::with_capacity(1 << 20, f))
            .map_err(|e| tiff_err(path, e))?
            .with_limits(tiff_limits());
        let first = page_info(path, &mut d, 0)?;
        let spacing = read_spacing(&mut d);
        let mut pages = 1usize;
        while d.more_images() {
            d.next_image().map_err(|e| tiff_err(path, e))?;
            let info = page_info(path, &mut d, pages)?;
            if (info.width, info.height) != (first.width, first.height) || info.dtype != first.dtype
            {
                return Err(VolumeError::format(
                    path,
                    format!("page {pages} differs from page 0 in size or type"),
                ));
            }
            pages += 1;
        }
        Ok(TiffPages {
            path: path.to_path_buf(),
            d,
            shape: [pages, first.height as usize, first.width as usize],
            dtype: first.dtype,
            spacing,
        })
    }

    fn fill<T: Voxel>(&mut self, z0: usize, buf: &mut [T]) -> Result<()> {
        let plane = self.shape[1] * self.shape[2];
        for (k, page) in buf.chunks_mut(plane).enumerate() {
            self.d
                .seek_to_image(z0 + k)
                .map_err(|e| tiff_err(&self.path, e))?;
            self.d
                .read_image_bytes(bytemuck::cast_slice_mut(page))
                .map_err(|e| tiff_err(&self.path, e))?;
        }
        Ok(())
    }
}

impl crate::io::zarr::SliceSource for TiffPages {
    fn fill_u8(&mut self, z0: usize, buf: &mut [u8]) -> Result<()> {
        self.fill(z0, buf)
    }
    fn fill_u16(&mut self, z0: usize, buf: &mut [u16]) -> Result<()> {
        self.fill(z0, buf)
    }
    fn fill_u32(&mut self, z0: usize, buf: &mut [u32]) -> Result<()> {
        self.fill(z0, buf)
    }
    fn fill_f32(&mut self, z0: usize, buf: &mut [f32]) -> Result<()> {
        self.fill(z0, buf)
    }
}
