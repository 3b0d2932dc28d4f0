//! A directory of 2D slices (TIFF or PNG), one file per z, in natural order: `slice2` comes
//! before `slice10`, as a person numbering files expects.

use crate::error::{Result, VolumeError};
use crate::volume::{AnyVolume, Volume};
use std::path::{Path, PathBuf};

/// Compare names so that digit runs compare by value.
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    let (mut ia, mut ib) = (a.chars().peekable(), b.chars().peekable());
    loop {
        match (ia.peek().copied(), ib.peek().copied()) {
            (None, None) => return std::cmp::Ordering::Equal,
            (None, _) => return std::cmp::Ordering::Less,
            (_, None) => return std::cmp::Ordering::Greater,
            (Some(ca), Some(cb)) if ca.is_ascii_digit() && cb.is_ascii_digit() => {
                let mut na = String::new();
                while let Some(c) = ia.peek().copied().filter(char::is_ascii_digit) {
                    na.push(c);
                    ia.next();
                }
                let mut nb = String::new();
                while let Some(c) = ib.peek().copied().filter(char::is_ascii_digit) {
                    nb.push(c);
                    ib.next();
                }
                let ta = na.trim_start_matches('0');
                let tb = nb.trim_start_matches('0');
                let o = ta
                    .len()
                    .cmp(&tb.len())
                    .then_with(|| ta.cmp(tb))
                    .then_with(|| na.len().cmp(&nb.len()));
                if o != std::cmp::Ordering::Equal {
                    return o;
                }
            }
            (Some(ca), Some(cb)) => {
                if ca != cb {
                    return ca.cmp(&cb);
                }
                ia.next();
                ib.next();
            }
        }
    }
}

/// The slice files of a directory in natural order (TIFF and PNG; other files are ignored).
pub fn list_slices(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| VolumeError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "tif" | "tiff" | "png")
                })
        })
        .collect();
    files.sort_by(|a, b| {
        natural_cmp(
            &a.file_name().unwrap().to_string_lossy(),
            &b.file_name().unwrap().to_string_lossy(),
        )
    });
    if files.is_empty() {
        return Err(VolumeError::format(
            dir,
            "directory holds no .tif/.tiff/.png slices",
        ));
    }
    Ok(files)
}

pub(crate) fn read_png(path: &Path) -> Result<AnyVolume> {
    let img =
        image::open(path).map_err(|e| VolumeError::format(path, format!("unreadable PNG: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok(match img {
        image::DynamicImage::ImageLuma8(b) => {
            AnyVolume::U8(Volume::new([1, h, w], [1.0; 3], b.into_raw())?)
        }
        image::DynamicImage::ImageLuma16(b) => {
            AnyVolume::U16(Volume::new([1, h, w], [1.0; 3], b.into_raw())?)
        }
        other => {
            return Err(VolumeError::unsupported(
                path,
                format!(
                    "PNG colour type {:?}: slices must be 8- or 16-bit greyscale",
                    other.color()
                ),
            ))
        }
    })
}

fn read_one(p: &Path) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    match p
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("png") => Ok((read_png(p)?, None)),
        _ => super::tiff_io::read_tiff(p),
    }
}

pub(crate) fn read_slice_dir(dir: &Path) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    let files = list_slices(dir)?;
    let (first, spacing) = read_one(&files[0])?;
    let [_, ny, nx] = first.shape();
    let dtype = first.dtype();
    let mut parts = vec![first];
    for f in &files[1..] {
        let (v, _) = read_one(f)?;
        if v.shape()[1..] != [ny, nx] || v.dtype() != dtype {
            return Err(VolumeError::format(
                f,
                format!(
                    "slice is {}x{} {} but {} is {nx}x{ny} {dtype}: all slices must have the same size and type",
                    v.shape()[2],
                    v.shape()[1],
                    v.dtype(),
                    files[0].display()
                ),
            ));
        }
        parts.push(v);
    }
    let nz: usize = parts.iter().map(|p| p.shape()[0]).sum();
    let shape = [nz, ny, nx];
    crate::budget::check_voxels(dir, shape, dtype.size(), "slice folder")?;
    // A bad file spacing travels on to the caller's bounds check (which an override skips).
    let sp = spacing
        .filter(|s| s.iter().all(|x| x.is_finite() && *x > 0.0))
        .unwrap_or([1.0; 3]);
    macro_rules! cat {
        ($var:ident) => {{
            let mut data = Vec::with_capacity(nz * ny * nx);
            for p in parts {
                if let AnyVolume::$var(v) = p {
                    data.extend_from_slice(v.data());
                }
            }
            AnyVolume::$var(Volume::new(shape, sp, data)?)
        }};
    }
    let v = match dtype {
        crate::DType::U8 => cat!(U8),
        crate::DType::U16 => cat!(U16),
        crate::DType::U32 => cat!(U32),
        crate::DType::F32 => cat!(F32),
    };
    Ok((v, spacing))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec![
            "slice10.tif",
            "slice2.tif",
            "slice1.tif",
            "slice02b.tif",
            "a.tif",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            [
                "a.tif",
                "slice1.tif",
                "slice2.tif",
                "slice02b.tif",
                "slice10.tif"
            ]
        );
    }
}
