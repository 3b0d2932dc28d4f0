//! NRRD (Teem) volumes: a text header, then raw or gzip-compressed data, attached or detached.
//! No maintained crate reads NRRD, and the subset CT data uses is short to write.
//!
//! Spacing comes from `spacings` or the diagonal of `space directions`; lengths are taken in
//! `space units` when given, otherwise in millimetres (the convention of 3D Slicer and ITK).

use super::Endian;
use crate::error::{Result, VolumeError};
use crate::volume::{each, AnyVolume, Volume};
use crate::voxel::{DType, Voxel};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

fn parse_vec(path: &Path, s: &str) -> Result<Vec<f64>> {
    if !(s.starts_with('(') && s.ends_with(')')) {
        return Err(VolumeError::format(
            path,
            format!("bad vector `{s}` (expected `(x,y,z)`)"),
        ));
    }
    s.trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| VolumeError::format(path, format!("bad number `{t}` in `{s}`")))
        })
        .collect()
}

fn unit_m(u: &str) -> Option<f64> {
    match u.trim().trim_matches('"') {
        "m" => Some(1.0),
        "mm" => Some(1e-3),
        "um" | "µm" | "micron" => Some(1e-6),
        "nm" => Some(1e-9),
        _ => None,
    }
}

pub(crate) fn read_nrrd(path: &Path) -> Result<(AnyVolume, Option<[f64; 3]>)> {
    let f = std::fs::File::open(path).map_err(|e| VolumeError::io(path, e))?;
    let mut r = BufReader::new(f);
    let mut line = String::new();
    r.read_line(&mut line)
        .map_err(|e| VolumeError::io(path, e))?;
    if !line.starts_with("NRRD000") {
        return Err(VolumeError::format(
            path,
            "not a NRRD file (missing NRRD000x magic)",
        ));
    }
    let mut fields = std::collections::HashMap::new();
    loop {
        line.clear();
        // A header line longer than 64 KiB is not NRRD; bounding it keeps a binary file
        // misnamed .nrrd from being read into one string.
        let n = (&mut r)
            .take(1 << 16)
            .read_line(&mut line)
            .map_err(|e| VolumeError::io(path, e))?;
        if n == 0 {
            break; // detached header files may end here
        }
        if n == 1 << 16 && !line.ends_with('\n') {
            return Err(VolumeError::format(path, "NRRD header line over 64 KiB"));
        }
        let l = line.trim_end_matches(['\n', '\r']);
        if l.is_empty() {
            break;
        }
        if l.starts_with('#') {
            continue;
        }
        if let Some((k, v)) = l.split_once(": ") {
            fields.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
        } else if let Some((k, v)) = l.split_once(":=") {
            fields.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
        } else {
            return Err(VolumeError::format(
                path,
                format!("malformed NRRD header line `{l}`"),
            ));
        }
    }
    let get = |k: &str| {
        fields
            .get(k)
            .map(String::as_str)
            .ok_or_else(|| VolumeError::format(path, format!("NRRD header has no `{k}` field")))
    };
    let dtype = match get("type")? {
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => DType::U8,
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => DType::U16,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => DType::U32,
        "float" => DType::F32,
        t => {
            return Err(VolumeError::unsupported(
                path,
                format!("NRRD type `{t}` (supported: uint8, uint16, uint32, float)"),
            ))
        }
    };
    let dim: usize = get("dimension")?
        .parse()
        .map_err(|_| VolumeError::format(path, "bad `dimension`"))?;
    let sizes: Vec<usize> = get("sizes")?
        .split_whitespace()
        .map(|s| {
            s.parse()
                .map_err(|_| VolumeError::format(path, format!("bad size `{s}`")))
        })
        .collect::<Result<_>>()?;
    if sizes.len() != dim || !(2..=3).contains(&dim) {
        return Err(VolumeError::unsupported(
            path,
            format!("NRRD with dimension {dim} and sizes {sizes:?}: only 2D and 3D scalar volumes"),
        ));
    }
    // Only scalar samples are voxels: an RGB or vector axis read as space would give a volume
    // three (or N) voxels wide that looks plausible.
    if let Some(kinds) = fields.get("kinds") {
        for k in kinds.split_whitespace() {
            let k = k.to_ascii_lowercase();
            if !matches!(k.as_str(), "domain" | "space" | "none" | "???") {
                return Err(VolumeError::unsupported(
                    path,
                    format!("NRRD axis kind `{k}` (kinds: {kinds}): only scalar volumes, whose axes are all domain/space"),
                ));
            }
        }
    }
    // NRRD lists the fastest axis first.
    let shape = if dim == 3 {
        [sizes[2], sizes[1], sizes[0]]
    } else {
        [1, sizes[1], sizes[0]]
    };
    let endian = match fields.get("endian").map(String::as_str) {
        Some("big") => Endian::Big,
        Some("little") | None => Endian::Little,
        Some(e) => return Err(VolumeError::format(path, format!("bad endian `{e}`"))),
    };
    let unit = fields
        .get("space units")
        .and_then(|u| u.split_whitespace().next().and_then(unit_m))
        .unwrap_or(1e-3);
    let mut sp_xyz: Option<Vec<f64>> = None;
    if let Some(s) = fields.get("spacings") {
        sp_xyz = Some(
            s.split_whitespace()
                .map(|t| {
                    // "nan" is NRRD's "unknown"; anything else that is not a number is a
                    // broken header.
                    t.parse::<f64>().map_err(|_| {
                        VolumeError::format(path, format!("bad number `{t}` in spacings `{s}`"))
                    })
                })
                .collect::<Result<Vec<f64>>>()?,
        );
    } else if let Some(s) = fields.get("space directions") {
        let mut v = Vec::new();
        for (i, d) in s.split_whitespace().enumerate() {
            if d == "none" {
                continue;
            }
            let c = parse_vec(path, d)?;
            // Length of the direction vector = spacing along that axis (handles rotated frames).
            let len = c.iter().map(|x| x * x).sum::<f64>().sqrt();
            let _ = i;
            v.push(len);
        }
        sp_xyz = Some(v);
    }
    let spacing = match sp_xyz {
        // NaN is NRRD's "unknown" (the volume then has no spacing, with the usual warning);
        // any other value is kept as written, so that zero, negative or infinite spacings are
        // refused by read_volume_with_source's bounds check instead of passing for missing.
        Some(v) if v.len() >= dim && !v.iter().take(dim).any(|s| s.is_nan()) => {
            if dim == 3 {
                Some([v[2] * unit, v[1] * unit, v[0] * unit])
            } else {
                Some([v[0] * unit, v[1] * unit, v[0] * unit])
            }
        }
        _ => None,
    };
    let encoding = get("encoding")?.to_string();
    // Declared sizes are checked before anything is allocated (crate::budget): against the
    // budget always, and for raw encoding against the length of the file holding the data.
    let need = crate::budget::check_voxels(path, shape, dtype.size(), "NRRD header")?;
    let data_file = fields
        .get("data file")
        .or(fields.get("datafile"))
        .map(|df| path.parent().unwrap_or(Path::new(".")).join(df));
    if encoding == "raw" {
        let p = data_file.as_deref().unwrap_or(path);
        let len = std::fs::metadata(p)
            .map_err(|e| VolumeError::io(p, e))?
            .len();
        crate::budget::check_in_file(p, 0, need, len, "NRRD header")?;
    }
    let mut payload: Box<dyn Read> = if let Some(p) = data_file {
        Box::new(BufReader::new(
            std::fs::File::open(&p).map_err(|e| VolumeError::io(&p, e))?,
        ))
    } else {
        Box::new(r)
    };
    // Line skips (ASCII header lines before a detached payload) are not supported; ignoring
    // one would read header text as voxels.
    if let Some(ls) = fields.get("line skip").filter(|v| v.trim() != "0") {
        return Err(VolumeError::unsupported(
            path,
            format!("NRRD `line skip: {ls}` (only byte skip is supported)"),
        ));
    }
    if let Some(skip) = fields.get("byte skip") {
        let n: u64 = skip
            .parse()
            .map_err(|_| VolumeError::unsupported(path, format!("byte skip `{skip}`")))?;
        std::io::copy(&mut (&mut payload).take(n), &mut std::io::sink())
            .map_err(|e| VolumeError::io(path, e))?;
    }
    let mut payload: Box<dyn Read> = match encoding.as_str() {
        "raw" => payload,
        "gzip" | "gz" => Box::new(flate2::read::MultiGzDecoder::new(payload)),
        e => {
            return Err(VolumeError::unsupported(
                path,
                format!("NRRD encoding `{e}` (supported: raw, gzip)"),
            ))
        }
    };
    let sp = spacing
        .filter(|s| s.iter().all(|x| x.is_finite() && *x > 0.0))
        .unwrap_or([1.0; 3]);
    fn load<T: Voxel>(
        path: &Path,
        r: &mut dyn Read,
        shape: [usize; 3],
        sp: [f64; 3],
        endian: Endian,
    ) -> Result<Volume<T>> {
        let n = crate::volume::check_geometry(shape, sp)?;
        let mut data = vec![T::default(); n];
        r.read_exact(bytemuck::cast_slice_mut(&mut data))
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    VolumeError::format(
                        path,
                        format!("NRRD data is truncated: expected {n} voxels"),
                    )
                } else {
                    VolumeError::format(path, format!("NRRD data unreadable: {e}"))
                }
            })?;
        if (endian == Endian::Big) == cfg!(target_endian = "little") {
            data.iter_mut().for_each(|v| *v = v.swap_bytes());
        }
        Volume::new(shape, sp, data)
    }
    let v = match dtype {
        DType::U8 => AnyVolume::U8(load(path, &mut payload, shape, sp, endian)?),
        DType::U16 => AnyVolume::U16(load(path, &mut payload, shape, sp, endian)?),
        DType::U32 => AnyVolume::U32(load(path, &mut payload, shape, sp, endian)?),
        DType::F32 => AnyVolume::F32(load(path, &mut payload, shape, sp, endian)?),
    };
    crate::io::expect_end(path, &mut payload, "NRRD")?;
    Ok((v, spacing))
}

/// Write an attached NRRD with gzip or raw encoding, spacing in millimetres.
pub(crate) fn write_nrrd(w: &mut dyn Write, v: &AnyVolume, gzip: bool) -> std::io::Result<()> {
    let [nz, ny, nx] = v.shape();
    let sp = v.spacing_m();
    let o = v.origin_m();
    let ty = match v.dtype() {
        DType::U8 => "uint8",
        DType::U16 => "uint16",
        DType::U32 => "uint32",
        DType::F32 => "float",
    };
    write!(
        w,
        "NRRD0004\n# written by grainbreak {}\ntype: {ty}\ndimension: 3\nspace: left-posterior-superior\nsizes: {nx} {ny} {nz}\n\
         space directions: ({},0,0) (0,{},0) (0,0,{})\nspace units: \"mm\" \"mm\" \"mm\"\nspace origin: ({},{},{})\n\
         kinds: domain domain domain\nendian: little\nencoding: {}\n\n",
        env!("CARGO_PKG_VERSION"),
        sp[2] * 1e3,
        sp[1] * 1e3,
        sp[0] * 1e3,
        o[2] * 1e3,
        o[1] * 1e3,
        o[0] * 1e3,
        if gzip { "gzip" } else { "raw" }
    )?;
    if gzip {
        let mut gz = flate2::write::GzEncoder::new(w, flate2::Compression::fast());
        each!(v, x => super::raw::write_raw_data(&mut gz, x, Endian::Little))?;
        gz.finish()?;
        Ok(())
    } else {
        each!(v, x => super::raw::write_raw_data(w, x, Endian::Little))
    }
}
