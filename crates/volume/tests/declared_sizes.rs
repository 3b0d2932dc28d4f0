//! Issue 16 items 2, 3 and 5: a header may declare any size; the readers refuse what the file
//! cannot hold or the memory budget cannot take, with an error and before allocating (without
//! the checks each of these aborted the process with "memory allocation of N bytes failed" or
//! panicked with "capacity overflow"). The inputs are made here, byte by byte.

use grainbreak_volume::io::{Endian, RawSpec};
use grainbreak_volume::phantom::{validate, PhantomParams};
use grainbreak_volume::{read_volume, write_volume, AnyVolume, DType, Volume};
use std::io::Write;
use std::path::Path;

fn small() -> AnyVolume {
    let data: Vec<u16> = (0..16 * 16 * 8u32).map(|i| (i % 251) as u16).collect();
    AnyVolume::U16(Volume::new([8, 16, 16], [1e-5; 3], data).unwrap())
}

fn err(p: &Path) -> String {
    match read_volume(p, &Default::default()) {
        Ok(v) => panic!("{}: read as {:?}", p.display(), v.shape()),
        Err(e) => e.to_string(),
    }
}

fn gzip(b: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(b).unwrap();
    e.finish().unwrap()
}

/// A valid 16x16x8 NIfTI-1 file with its fields patched.
fn nifti(patch: impl Fn(&mut Vec<u8>)) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.nii");
    write_volume(&p, &small()).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    patch(&mut b);
    b
}

#[test]
fn nifti_dims_larger_than_the_file_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    // dim[1..=3] (i16 at bytes 42, 44, 46) = 32767: 7e13 bytes declared in a 4 KB file.
    let b = nifti(|b| {
        for at in [42, 44, 46] {
            b[at..at + 2].copy_from_slice(&32767i16.to_le_bytes());
        }
    });
    let p = dir.path().join("big.nii");
    std::fs::write(&p, &b).unwrap();
    let e = err(&p);
    assert!(
        e.contains("memory budget") || e.contains("file has only"),
        "{e}"
    );
    // 512^3 u16 (256 MiB) fits any budget but not the 4 KB file: the file's length refuses it.
    let b512 = nifti(|b| {
        for at in [42, 44, 46] {
            b[at..at + 2].copy_from_slice(&512i16.to_le_bytes());
        }
    });
    let p = dir.path().join("512.nii");
    std::fs::write(&p, &b512).unwrap();
    let e = err(&p);
    assert!(e.contains("file has only"), "{e}");
    // Compressed, the file's length says nothing: the budget refuses it.
    let pz = dir.path().join("big.nii.gz");
    std::fs::write(&pz, gzip(&b)).unwrap();
    let e = err(&pz);
    assert!(e.contains("memory budget"), "{e}");
}

#[test]
fn nifti_vox_offset_past_the_end_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    for off in [1e12f32, 1e30] {
        // vox_offset: f32 at byte 108.
        let b = nifti(|b| b[108..112].copy_from_slice(&off.to_le_bytes()));
        let p = dir.path().join("off.nii");
        std::fs::write(&p, &b).unwrap();
        let e = err(&p);
        assert!(e.contains("vox_offset") || e.contains("past"), "{off}: {e}");
        let pz = dir.path().join("off.nii.gz");
        std::fs::write(&pz, gzip(&b)).unwrap();
        let e = err(&pz);
        assert!(
            e.contains("vox_offset") || e.contains("memory"),
            "{off}: {e}"
        );
    }
}

#[test]
fn nrrd_sizes_larger_than_the_file_or_budget_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    for enc in ["raw", "gzip"] {
        let mut b = format!(
            "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 100000 100000 100000\nencoding: {enc}\n\n"
        )
        .into_bytes();
        let payload = vec![0u8; 2048];
        if enc == "gzip" {
            b.extend_from_slice(&gzip(&payload));
        } else {
            b.extend_from_slice(&payload);
        }
        let p = dir.path().join(format!("{enc}.nrrd"));
        std::fs::write(&p, &b).unwrap();
        let e = err(&p);
        assert!(e.contains("bytes") || e.contains("memory"), "{enc}: {e}");
    }
    // A product that overflows u64 is refused as such, not wrapped.
    let mut b =
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4294967296 4294967296 8\nencoding: raw\n\n"
            .to_vec();
    b.extend_from_slice(&[0u8; 64]);
    let p = dir.path().join("wrap.nrrd");
    std::fs::write(&p, &b).unwrap();
    let e = err(&p);
    assert!(e.contains("overflows 64 bits"), "{e}");
}

/// A little-endian TIFF whose `n` pages all declare 2048x2048 8-bit, one strip of
/// `strip_bytes` each (4 MiB: what a page needs), all pointing at the same 16 bytes at offset 8: 2.5 MB on disk for n = 20,000,
/// 84 GB declared.
fn many_ifd_tiff(n: usize, strip_bytes: u32) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(b"II*\0");
    b.extend_from_slice(&24u32.to_le_bytes()); // first IFD after the strip
    b.extend_from_slice(&[0u8; 16]); // the strip, bytes 8..24
    let entries: [(u16, u16, u32); 8] = [
        (256, 4, 2048),        // ImageWidth, LONG
        (257, 4, 2048),        // ImageLength
        (258, 3, 8),           // BitsPerSample, SHORT
        (259, 3, 1),           // Compression: none
        (262, 3, 1),           // Photometric: black is zero
        (273, 4, 8),           // StripOffsets
        (278, 4, 2048),        // RowsPerStrip
        (279, 4, strip_bytes), // StripByteCounts
    ];
    let ifd_len = 2 + entries.len() * 12 + 4;
    for i in 0..n {
        let start = 24 + i * ifd_len;
        b.extend_from_slice(&(entries.len() as u16).to_le_bytes());
        for (tag, ty, v) in entries {
            b.extend_from_slice(&tag.to_le_bytes());
            b.extend_from_slice(&ty.to_le_bytes());
            b.extend_from_slice(&1u32.to_le_bytes());
            if ty == 3 {
                b.extend_from_slice(&(v as u16).to_le_bytes());
                b.extend_from_slice(&[0, 0]);
            } else {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        let next = if i + 1 < n { start + ifd_len } else { 0 };
        b.extend_from_slice(&(next as u32).to_le_bytes());
    }
    b
}

#[test]
fn tiff_pages_declaring_more_than_the_budget_are_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ifds.tif");
    std::fs::write(&p, many_ifd_tiff(20_000, 2048 * 2048)).unwrap();
    let e = err(&p);
    // Refused by the budget (default 3/4 of memory) before the 84 GB buffer is allocated.
    assert!(e.contains("memory budget"), "{e}");
    // The same pages declaring 16-byte strips are refused as short strips.
    std::fs::write(&p, many_ifd_tiff(3, 16)).unwrap();
    let e = err(&p);
    assert!(e.contains("strips hold 16 bytes"), "{e}");
}

#[test]
fn raw_shapes_the_file_cannot_hold_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("r.raw");
    std::fs::write(&p, [0u8; 8]).unwrap();
    let read = |shape: [usize; 3], endian, offset| {
        let o = grainbreak_volume::ReadOptions {
            raw: Some(RawSpec {
                shape,
                dtype: DType::F32,
                endian,
                offset,
            }),
            voxel_size_m: Some([1e-5; 3]),
        };
        read_volume(&p, &o).map(|v| v.shape())
    };
    for endian in [Endian::Little, Endian::Big] {
        assert!(read([1, 2, 2305843009213693952], endian, 8).is_err());
        assert!(read([usize::MAX, usize::MAX, 2], endian, 0).is_err());
        assert!(read([1, 1, 1], endian, usize::MAX).is_err());
    }
    // The one shape the file holds reads.
    assert_eq!(read([1, 1, 2], Endian::Little, 0).unwrap(), [1, 1, 2]);
}

#[test]
fn phantom_shapes_that_wrap_or_exceed_memory_are_errors() {
    let p = |shape| PhantomParams {
        shape,
        ..PhantomParams::default()
    };
    let e = validate(&p([4294967296, 4294967296, 8]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("2e9 voxels"), "{e}");
    assert!(validate(&p([usize::MAX, 2, 8])).is_err());
    assert!(validate(&p([64, 64, 64])).is_ok());
}
