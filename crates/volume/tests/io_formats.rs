//! Round trips through every format and element type, files built byte by byte the way other
//! tools write them, real data from ../shared when present, and every kind of bad input.

use grainbreak_volume::io::{
    read_volume_with_source, write_volume_with, SpacingSource, TiffCompression, WriteOptions,
};
use grainbreak_volume::{read_volume, AnyVolume, DType, Endian, RawSpec, ReadOptions, Volume};
use std::io::Write;
use std::path::{Path, PathBuf};

const SP: [f64; 3] = [30e-6, 20e-6, 10e-6];

fn ramp<T: grainbreak_volume::Voxel>(shape: [usize; 3], f: impl Fn(usize) -> f64) -> Volume<T> {
    let n = shape.iter().product();
    Volume::new(shape, SP, (0..n).map(|i| T::from_f64(f(i))).collect()).unwrap()
}

fn samples() -> Vec<AnyVolume> {
    let s = [3, 5, 7];
    vec![
        AnyVolume::U8(ramp(s, |i| (i * 7 % 256) as f64)),
        AnyVolume::U16(ramp(s, |i| (i * 977 % 65536) as f64)),
        AnyVolume::U32(ramp(s, |i| (i as f64) * 1.0e7)),
        AnyVolume::F32(ramp(s, |i| (i as f64) * 0.37 - 11.5)),
    ]
}

fn same_data(a: &AnyVolume, b: &AnyVolume) -> bool {
    match (a, b) {
        (AnyVolume::U8(x), AnyVolume::U8(y)) => x.data() == y.data(),
        (AnyVolume::U16(x), AnyVolume::U16(y)) => x.data() == y.data(),
        (AnyVolume::U32(x), AnyVolume::U32(y)) => x.data() == y.data(),
        (AnyVolume::F32(x), AnyVolume::F32(y)) => x.data() == y.data(),
        _ => false,
    }
}

fn close_spacing(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-6 * y)
}

#[test]
fn round_trip_every_format_and_dtype() {
    let d = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, WriteOptions)> = vec![
        ("tif", WriteOptions::default()),
        (
            "tif",
            WriteOptions {
                tiff_compression: TiffCompression::Lzw,
                ..Default::default()
            },
        ),
        (
            "tif",
            WriteOptions {
                tiff_compression: TiffCompression::Deflate,
                ..Default::default()
            },
        ),
        ("nrrd", WriteOptions::default()),
        (
            "nrrd",
            WriteOptions {
                nrrd_raw: true,
                ..Default::default()
            },
        ),
        ("nii", WriteOptions::default()),
        ("nii.gz", WriteOptions::default()),
    ];
    for v in samples() {
        for (i, (ext, o)) in cases.iter().enumerate() {
            let p = d.path().join(format!("v{}_{i}.{ext}", v.dtype()));
            write_volume_with(&p, &v, o).unwrap();
            let (r, src) = read_volume_with_source(&p, &ReadOptions::default()).unwrap();
            assert_eq!(r.shape(), v.shape(), "{p:?}");
            assert_eq!(r.dtype(), v.dtype(), "{p:?}");
            assert!(same_data(&r, &v), "{p:?} data differ");
            assert_eq!(src, SpacingSource::File, "{p:?}");
            assert!(
                close_spacing(r.spacing_m(), SP),
                "{p:?}: {:?}",
                r.spacing_m()
            );
        }
        for e in [Endian::Little, Endian::Big] {
            let p = d.path().join(format!("v{}_{e:?}.raw", v.dtype()));
            write_volume_with(
                &p,
                &v,
                &WriteOptions {
                    raw_endian: Some(e),
                    ..Default::default()
                },
            )
            .unwrap();
            let o = ReadOptions {
                raw: Some(RawSpec {
                    shape: v.shape(),
                    dtype: v.dtype(),
                    endian: e,
                    offset: 0,
                }),
                voxel_size_m: Some(SP),
            };
            let r = read_volume(&p, &o).unwrap();
            assert!(same_data(&r, &v), "{p:?}");
        }
    }
}

#[test]
fn labels_round_trip_through_tiff_and_nrrd() {
    let d = tempfile::tempdir().unwrap();
    let l: Volume<u32> = ramp([4, 6, 8], |i| {
        if i % 5 == 0 {
            0.0
        } else {
            (i * 123_457) as f64
        }
    });
    for ext in ["tif", "nrrd"] {
        let p = d.path().join(format!("labels.{ext}"));
        grainbreak_volume::write_labels(&p, &l).unwrap();
        let r = read_volume(&p, &ReadOptions::default())
            .unwrap()
            .into_labels()
            .unwrap();
        assert_eq!(r.data(), l.data());
        assert!(close_spacing(r.spacing_m(), SP));
    }
}

/// A minimal TIFF writer, as other software lays files out: strips, optional ImageJ
/// description and resolution tags, either byte order.
#[allow(clippy::too_many_arguments)] // one knob per TIFF layout choice under test
fn build_tiff(
    be: bool,
    w: u32,
    h: u32,
    bits: u16,
    fmt: u16,
    pages: &[Vec<u8>],
    desc: Option<&str>,
    res: Option<(u32, u32)>,
) -> Vec<u8> {
    let u16b = |v: u16| if be { v.to_be_bytes() } else { v.to_le_bytes() };
    let u32b = |v: u32| if be { v.to_be_bytes() } else { v.to_le_bytes() };
    let mut out: Vec<u8> = if be {
        b"MM\0*".to_vec()
    } else {
        b"II*\0".to_vec()
    };
    out.extend_from_slice(&u32b(0)); // patched below
    let mut next_ptr_pos = 4usize;
    for (pi, data) in pages.iter().enumerate() {
        let data_off = out.len() as u32;
        out.extend_from_slice(data);
        let mut desc_off = 0u32;
        let d = if pi == 0 { desc } else { None };
        if let Some(s) = d {
            desc_off = out.len() as u32;
            out.extend_from_slice(s.as_bytes());
            out.push(0);
        }
        let res_off = out.len() as u32;
        if let Some((n, dd)) = res {
            for _ in 0..2 {
                out.extend_from_slice(&u32b(n));
                out.extend_from_slice(&u32b(dd));
            }
        }
        if out.len() % 2 == 1 {
            out.push(0);
        }
        let ifd_off = out.len() as u32;
        out[next_ptr_pos..next_ptr_pos + 4].copy_from_slice(&u32b(ifd_off));
        let mut entries: Vec<(u16, u16, u32, [u8; 4])> = Vec::new();
        let short = |v: u16| {
            let mut b = [0u8; 4];
            b[..2].copy_from_slice(&u16b(v));
            b
        };
        entries.push((256, 3, 1, short(w as u16)));
        entries.push((257, 3, 1, short(h as u16)));
        entries.push((258, 3, 1, short(bits)));
        entries.push((259, 3, 1, short(1)));
        entries.push((262, 3, 1, short(1)));
        if let Some(s) = d {
            entries.push((270, 2, s.len() as u32 + 1, u32b(desc_off)));
        }
        entries.push((273, 4, 1, u32b(data_off)));
        entries.push((277, 3, 1, short(1)));
        entries.push((278, 3, 1, short(h as u16)));
        entries.push((279, 4, 1, u32b(data.len() as u32)));
        if res.is_some() {
            entries.push((282, 5, 1, u32b(res_off)));
            entries.push((283, 5, 1, u32b(res_off + 8)));
            entries.push((296, 3, 1, short(1)));
        }
        entries.push((339, 3, 1, short(fmt)));
        out.extend_from_slice(&u16b(entries.len() as u16));
        for (tag, ty, count, val) in entries {
            out.extend_from_slice(&u16b(tag));
            out.extend_from_slice(&u16b(ty));
            out.extend_from_slice(&u32b(count));
            out.extend_from_slice(&val);
        }
        next_ptr_pos = out.len();
        out.extend_from_slice(&u32b(0));
    }
    out
}

#[test]
fn big_endian_imagej_tiff_from_other_software() {
    let d = tempfile::tempdir().unwrap();
    let (w, h) = (5u32, 3u32);
    let vals: Vec<Vec<u16>> = (0..2)
        .map(|z| (0..15).map(|i| 1000 * z + 17 * i as u16 + 3).collect())
        .collect();
    let pages: Vec<Vec<u8>> = vals
        .iter()
        .map(|p| p.iter().flat_map(|v| v.to_be_bytes()).collect())
        .collect();
    // ImageJ: resolution in pixels per micron, z spacing in the description.
    let desc = "ImageJ=1.53t\nimages=2\nslices=2\nunit=micron\nspacing=12.5\nloop=false\n";
    let bytes = build_tiff(true, w, h, 16, 1, &pages, Some(desc), Some((1, 20)));
    let p = d.path().join("be.tif");
    std::fs::write(&p, bytes).unwrap();
    let (v, src) = read_volume_with_source(&p, &ReadOptions::default()).unwrap();
    assert_eq!(src, SpacingSource::File);
    assert_eq!(v.shape(), [2, 3, 5]);
    assert!(
        close_spacing(v.spacing_m(), [12.5e-6, 20e-6, 20e-6]),
        "{:?}",
        v.spacing_m()
    );
    let AnyVolume::U16(v) = v else {
        panic!("dtype")
    };
    assert_eq!(v.get(1, 2, 4), vals[1][14]);
    assert_eq!(v.get(0, 0, 1), vals[0][1]);

    let fv: Vec<f32> = (0..15).map(|i| i as f32 * -0.25).collect();
    let bytes = build_tiff(
        true,
        w,
        h,
        32,
        3,
        &[fv.iter().flat_map(|v| v.to_be_bytes()).collect()],
        None,
        None,
    );
    std::fs::write(&p, bytes).unwrap();
    let (v, src) = read_volume_with_source(&p, &ReadOptions::default()).unwrap();
    assert_eq!(src, SpacingSource::Missing);
    let AnyVolume::F32(v) = v else {
        panic!("dtype")
    };
    assert_eq!(v.data(), &fv[..]);
}

#[test]
fn hand_written_nrrd_big_endian_gzip_with_space_directions() {
    let d = tempfile::tempdir().unwrap();
    let vals: Vec<u16> = (0..24).map(|i| i * 1000 + 1).collect();
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    for v in &vals {
        gz.write_all(&v.to_be_bytes()).unwrap();
    }
    let payload = gz.finish().unwrap();
    let header = "NRRD0004\n# Complete NRRD file format specification at:\n# http://teem.sourceforge.net/nrrd/format.html\n\
        type: unsigned short\ndimension: 3\nspace: left-posterior-superior\nsizes: 4 3 2\n\
        space directions: (0.02,0,0) (0,0.025,0) (0,0,0.05)\nkinds: domain domain domain\nendian: big\nencoding: gzip\nspace origin: (0,0,0)\n\n";
    let p = d.path().join("a.nrrd");
    let mut bytes = header.as_bytes().to_vec();
    bytes.extend_from_slice(&payload);
    std::fs::write(&p, bytes).unwrap();
    let v = read_volume(&p, &ReadOptions::default()).unwrap();
    assert_eq!(v.shape(), [2, 3, 4]);
    assert!(
        close_spacing(v.spacing_m(), [50e-6, 25e-6, 20e-6]),
        "{:?}",
        v.spacing_m()
    );
    let AnyVolume::U16(v) = v else { panic!() };
    assert_eq!(v.data(), &vals[..]);
}

#[test]
fn hand_written_nifti_with_mm_pixdim() {
    let d = tempfile::tempdir().unwrap();
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (i, v) in [3i16, 4, 3, 2, 1].iter().enumerate() {
        h[40 + 2 * i..42 + 2 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes()); // uint8
    h[72..74].copy_from_slice(&8i16.to_le_bytes());
    for (i, v) in [1.0f32, 0.01, 0.02, 0.04].iter().enumerate() {
        h[76 + 4 * i..80 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[123] = 2; // mm
    h[344..348].copy_from_slice(b"n+1\0");
    let vals: Vec<u8> = (0..24).map(|i| i * 10).collect();
    h.extend_from_slice(&vals);
    let p = d.path().join("a.nii.gz");
    let mut gz = flate2::write::GzEncoder::new(
        std::fs::File::create(&p).unwrap(),
        flate2::Compression::default(),
    );
    gz.write_all(&h).unwrap();
    gz.finish().unwrap();
    let v = read_volume(&p, &ReadOptions::default()).unwrap();
    assert_eq!(v.shape(), [2, 3, 4]);
    assert!(
        close_spacing(v.spacing_m(), [40e-6, 20e-6, 10e-6]),
        "{:?}",
        v.spacing_m()
    );
    let AnyVolume::U8(v) = v else { panic!() };
    assert_eq!(v.get(1, 2, 3), 230);
}

fn le_i16(b: &[u8], o: usize) -> i16 {
    i16::from_le_bytes([b[o], b[o + 1]])
}
fn le_f32(b: &[u8], o: usize) -> f32 {
    f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// Anisotropic spacing (z, y, x) = (10, 20, 30) um and a non-zero origin: the written header
/// must say pixdim = (dx, dy, dz) = (30, 20, 10) um, qform and sform code 1 with identity
/// rotation, and srow = diag(pixdim) with the origin (x, y, z) in the 4th column, so that
/// voxel (i, j, k) = (x, y, z index) lies at origin + pixdim * index in every viewer.
#[test]
fn nifti_header_places_anisotropic_volume_with_origin() {
    let d = tempfile::tempdir().unwrap();
    let (sp, origin) = ([10e-6, 20e-6, 30e-6], [0.5e-3, -1.25e-3, 2e-3]);
    let shape = [2, 3, 4];
    let data: Vec<u16> = (0..24).map(|i| 1000 + 37 * i).collect();
    let v = AnyVolume::U16(Volume::new(shape, sp, data).unwrap().with_origin(origin));
    for ext in ["nii", "nii.gz"] {
        let p = d.path().join(format!("aniso.{ext}"));
        write_volume_with(&p, &v, &WriteOptions::default()).unwrap();
        let raw = std::fs::read(&p).unwrap();
        let b = if ext == "nii.gz" {
            let mut out = Vec::new();
            std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&raw[..]), &mut out)
                .unwrap();
            out
        } else {
            raw
        };
        assert_eq!(i32::from_le_bytes([b[0], b[1], b[2], b[3]]), 348);
        let dims: Vec<i16> = (0..4).map(|i| le_i16(&b, 40 + 2 * i)).collect();
        assert_eq!(
            dims,
            [3, 4, 3, 2],
            "{ext}: dim[1] is x (fastest), dim[3] is z"
        );
        let pixdim: Vec<f32> = (0..4).map(|i| le_f32(&b, 76 + 4 * i)).collect();
        assert_eq!(
            pixdim,
            [1.0, 30.0, 20.0, 10.0],
            "{ext}: qfac 1, then dx dy dz in um"
        );
        assert_eq!(b[123] & 7, 3, "{ext}: xyzt_units micrometre");
        assert_eq!(le_i16(&b, 252), 1, "{ext}: qform_code");
        assert_eq!(le_i16(&b, 254), 1, "{ext}: sform_code");
        let quat: Vec<f32> = (0..6).map(|i| le_f32(&b, 256 + 4 * i)).collect();
        assert_eq!(
            quat,
            [0.0, 0.0, 0.0, 2000.0, -1250.0, 500.0],
            "{ext}: quatern, qoffset"
        );
        let srow: Vec<f32> = (0..12).map(|i| le_f32(&b, 280 + 4 * i)).collect();
        #[rustfmt::skip]
        let want = [
            30.0, 0.0, 0.0, 2000.0,
            0.0, 20.0, 0.0, -1250.0,
            0.0, 0.0, 10.0, 500.0,
        ];
        assert_eq!(srow, want, "{ext}: srow_x, srow_y, srow_z");
        // The voxel at NIfTI index (i, j, k) = (3, 2, 1) is grainbreak's (z, y, x) = (1, 2, 3),
        // and the sform puts it at origin + (3 dx, 2 dy, 1 dz).
        let vox_offset = le_f32(&b, 108) as usize;
        let at = vox_offset + 2 * (3 + 4 * (2 + 3));
        assert_eq!(u16::from_le_bytes([b[at], b[at + 1]]), 1000 + 37 * 23);
        let world: Vec<f32> = (0..3)
            .map(|r| srow[4 * r] * 3.0 + srow[4 * r + 1] * 2.0 + srow[4 * r + 2] + srow[4 * r + 3])
            .collect();
        assert_eq!(world, [2090.0, -1210.0, 510.0]);

        let (r, src) = read_volume_with_source(&p, &ReadOptions::default()).unwrap();
        assert_eq!(src, SpacingSource::File);
        assert!(same_data(&r, &v), "{ext}");
        assert!(
            close_spacing(r.spacing_m(), sp),
            "{ext}: {:?}",
            r.spacing_m()
        );
        let o = r.origin_m();
        assert!(
            o.iter().zip(&origin).all(|(a, b)| (a - b).abs() < 1e-12),
            "{ext}: origin {o:?}"
        );
    }
}

/// A NIfTI header for a 4 x 3 x 2 (x, y, z) uint8 volume with mm units and the given qform /
/// sform fields, as other tools write them.
fn nifti_with_xform(qform: Option<([f32; 3], [f32; 3], f32)>, sform: Option<[f32; 12]>) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (i, v) in [3i16, 4, 3, 2, 1].iter().enumerate() {
        h[40 + 2 * i..42 + 2 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes());
    h[72..74].copy_from_slice(&8i16.to_le_bytes());
    let qfac = qform.map(|q| q.2).unwrap_or(1.0);
    for (i, v) in [qfac, 0.01, 0.02, 0.04].iter().enumerate() {
        h[76 + 4 * i..80 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[123] = 2; // mm
    if let Some((quat, off, _)) = qform {
        h[252..254].copy_from_slice(&1i16.to_le_bytes());
        for (i, x) in quat.iter().chain(&off).enumerate() {
            h[256 + 4 * i..260 + 4 * i].copy_from_slice(&x.to_le_bytes());
        }
    }
    if let Some(m) = sform {
        h[254..256].copy_from_slice(&2i16.to_le_bytes());
        for (i, x) in m.iter().enumerate() {
            h[280 + 4 * i..284 + 4 * i].copy_from_slice(&x.to_le_bytes());
        }
    }
    h[344..348].copy_from_slice(b"n+1\0");
    h.extend((0..24u8).map(|i| i * 10));
    h
}

#[test]
fn nifti_origin_read_from_aligned_sform_or_qform_only() {
    let d = tempfile::tempdir().unwrap();
    let read = |name: &str, h: Vec<u8>| {
        let p = d.path().join(name);
        std::fs::write(&p, h).unwrap();
        let v = read_volume(&p, &ReadOptions::default()).unwrap();
        assert!(
            close_spacing(v.spacing_m(), [40e-6, 20e-6, 10e-6]),
            "{name}"
        );
        v.origin_m()
    };
    let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12);
    #[rustfmt::skip]
    let aligned = [
        0.01, 0.0, 0.0, 1.5,
        0.0, 0.02, 0.0, -2.0,
        0.0, 0.0, 0.04, 0.25,
    ];
    // sform offsets (x, y, z) in mm -> origin (z, y, x) in m.
    let o = read("s.nii", nifti_with_xform(None, Some(aligned)));
    assert!(close(o, [0.25e-3, -2e-3, 1.5e-3]), "{o:?}");
    // The sform wins over a qform with other offsets.
    let o = read(
        "sq.nii",
        nifti_with_xform(Some(([0.0; 3], [9.0, 9.0, 9.0], 1.0)), Some(aligned)),
    );
    assert!(close(o, [0.25e-3, -2e-3, 1.5e-3]), "{o:?}");
    // qform alone, identity rotation.
    let o = read(
        "q.nii",
        nifti_with_xform(Some(([0.0; 3], [3.0, 4.0, -5.0], 1.0)), None),
    );
    assert!(close(o, [-5e-3, 4e-3, 3e-3]), "{o:?}");
    // Rotated or flipped maps have no (z, y, x) origin: it stays zero.
    #[rustfmt::skip]
    let swapped = [
        0.0, 0.02, 0.0, 1.5,
        0.01, 0.0, 0.0, -2.0,
        0.0, 0.0, 0.04, 0.25,
    ];
    assert_eq!(
        read("rot.nii", nifti_with_xform(None, Some(swapped))),
        [0.0; 3]
    );
    let mut flipped = aligned;
    flipped[0] = -0.01;
    assert_eq!(
        read("flip.nii", nifti_with_xform(None, Some(flipped))),
        [0.0; 3]
    );
    assert_eq!(
        read(
            "qrot.nii",
            nifti_with_xform(Some(([0.0, 0.0, 1.0], [3.0, 4.0, -5.0], 1.0)), None)
        ),
        [0.0; 3]
    );
    assert_eq!(
        read(
            "qflip.nii",
            nifti_with_xform(Some(([0.0; 3], [3.0, 4.0, -5.0], -1.0)), None)
        ),
        [0.0; 3]
    );
    // Neither set: origin zero, as before.
    assert_eq!(read("none.nii", nifti_with_xform(None, None)), [0.0; 3]);
}

#[test]
fn slice_directory_in_natural_order_and_mixed_sizes_rejected() {
    let d = tempfile::tempdir().unwrap();
    for z in 1..=12u8 {
        let img = image::GrayImage::from_pixel(6, 4, image::Luma([z * 10]));
        img.save(d.path().join(format!("slice{z}.png"))).unwrap();
    }
    std::fs::write(d.path().join("notes.txt"), "ignored").unwrap();
    let v = read_volume(d.path(), &ReadOptions::default()).unwrap();
    assert_eq!(v.shape(), [12, 4, 6]);
    let AnyVolume::U8(v) = v else { panic!() };
    let zs: Vec<u8> = (0..12).map(|z| v.get(z, 0, 0)).collect();
    assert_eq!(zs, (1..=12).map(|z| z * 10).collect::<Vec<u8>>());

    image::GrayImage::new(7, 4)
        .save(d.path().join("slice13.png"))
        .unwrap();
    let e = read_volume(d.path(), &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("same size"), "{e}");
}

fn err(p: &Path, o: &ReadOptions) -> String {
    read_volume(p, o).unwrap_err().to_string()
}

#[test]
fn bad_inputs_give_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let v = AnyVolume::U16(ramp([4, 16, 16], |i| i as f64));
    let good = d.path().join("good.tif");
    grainbreak_volume::write_volume(&good, &v).unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let p = d.path().join("trunc.tif");
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    let e = err(&p, &ReadOptions::default());
    assert!(
        e.contains("trunc.tif") && (e.contains("truncated") || e.contains("corrupt")),
        "{e}"
    );

    let p = d.path().join("garbage.tif");
    std::fs::write(&p, b"this is not a tiff at all").unwrap();
    assert!(err(&p, &ReadOptions::default()).contains("corrupt or misnamed"));

    let p = d.path().join("empty.nrrd");
    std::fs::write(&p, b"").unwrap();
    assert!(err(&p, &ReadOptions::default()).contains("empty"));

    // 16-bit signed samples.
    let p = d.path().join("signed.tif");
    std::fs::write(
        &p,
        build_tiff(false, 2, 2, 16, 2, &[vec![0u8; 8]], None, None),
    )
    .unwrap();
    let e = err(&p, &ReadOptions::default());
    assert!(e.contains("unsupported") && e.contains("signed"), "{e}");

    let p = d.path().join("rgb.png");
    image::RgbImage::new(3, 3).save(&p).unwrap();
    assert!(err(&p, &ReadOptions::default()).contains("greyscale"));

    let p = d.path().join("x.raw");
    std::fs::write(&p, vec![0u8; 1000]).unwrap();
    let o = ReadOptions {
        raw: Some(RawSpec {
            shape: [10, 10, 10],
            dtype: DType::U16,
            endian: Endian::Little,
            offset: 0,
        }),
        voxel_size_m: Some([1e-5; 3]),
    };
    let e = err(&p, &o);
    assert!(e.contains("1000 bytes") && e.contains("2000"), "{e}");
    assert!(err(&p, &ReadOptions::default()).contains("--shape"));

    let p = d.path().join("zero.nrrd");
    std::fs::write(
        &p,
        "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 0 4 4\nencoding: raw\n\n",
    )
    .unwrap();
    assert!(err(&p, &ReadOptions::default()).contains("zero-size"));

    let p = d.path().join("short.nrrd");
    let mut b = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n".to_vec();
    b.extend_from_slice(&[1u8; 10]);
    std::fs::write(&p, b).unwrap();
    assert!(err(&p, &ReadOptions::default()).contains("truncated"));

    let p = d.path().join("signed.nrrd");
    std::fs::write(
        &p,
        "NRRD0004\ntype: short\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n\n\0\0",
    )
    .unwrap();
    assert!(err(&p, &ReadOptions::default()).contains("unsupported"));

    let e = grainbreak_volume::write_volume(Path::new("/nonexistent-dir/out.tif"), &v)
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not exist"), "{e}");
    let e = grainbreak_volume::write_volume(&d.path().join("out.xyz"), &v)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot write"), "{e}");
    assert!(read_volume(&d.path().join("missing.tif"), &ReadOptions::default()).is_err());
}

#[test]
fn huge_raw_is_memory_mapped_not_copied() {
    // 1400^3 u16 = 5.5 GB as a sparse file: mapping it costs neither time nor memory.
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("big.raw");
    let n = 1400u64;
    let f = std::fs::File::create(&p).unwrap();
    if f.set_len(n * n * n * 2).is_err() {
        eprintln!("skipped: file system refuses a 5.5 GB sparse file");
        return;
    }
    drop(f);
    let o = ReadOptions {
        raw: Some(RawSpec {
            shape: [1400; 3],
            dtype: DType::U16,
            endian: Endian::Little,
            offset: 0,
        }),
        voxel_size_m: Some([20e-6; 3]),
    };
    let AnyVolume::U16(v) = read_volume(&p, &o).unwrap() else {
        panic!()
    };
    assert!(v.is_mapped());
    assert_eq!(v.shape(), [1400; 3]);
    assert_eq!(v.get(1399, 1399, 1399), 0);
    assert_eq!(v.slice_z(700).len(), 1400 * 1400);
}

fn shared(rel: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipped: {} not present", p.display());
        None
    }
}

#[test]
fn real_ct_from_shared_data() {
    if let Some(p) = shared("spam-snow-concrete/snow.tif") {
        let v = read_volume(&p, &ReadOptions::default()).unwrap();
        assert_eq!(v.shape(), [100, 100, 100]);
        assert_eq!(v.dtype(), DType::U16);
        let s = grainbreak_volume::stats::summarize(&v, &[50.0]);
        assert_eq!((s.min, s.max), (6237.0, 40103.0));
    }
    if let (Some(t), Some(r)) = (
        shared("furan-sand-ct/crop_gray_z0-96_y160-352_x160-352.tif"),
        shared("furan-sand-ct/crop_gray_z0-96_y160-352_x160-352_uint8_96x192x192.raw"),
    ) {
        let a = read_volume(&t, &ReadOptions::default()).unwrap();
        assert_eq!(a.shape(), [96, 192, 192]);
        assert_eq!(a.dtype(), DType::U8);
        let o = ReadOptions {
            raw: Some(RawSpec {
                shape: [96, 192, 192],
                dtype: DType::U8,
                endian: Endian::Little,
                offset: 0,
            }),
            voxel_size_m: None,
        };
        let b = read_volume(&r, &o).unwrap();
        assert!(
            same_data(&a, &b),
            "TIFF and raw copies of the furan crop differ"
        );
    }
}
