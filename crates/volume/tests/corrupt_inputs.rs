//! Issue 16 items 4-5: a corrupt gzip payload or bytes after the declared data are errors,
//! never a volume with changed voxels.

use grainbreak_volume::{read_volume, write_volume, AnyVolume, Volume};

fn volume() -> AnyVolume {
    // Varied values so that the deflate stream is not a trivial run.
    let data: Vec<u16> = (0..16 * 16 * 8u32)
        .map(|i| ((i * 2654435761) >> 20) as u16)
        .collect();
    AnyVolume::U16(Volume::new([8, 16, 16], [1e-5; 3], data).unwrap())
}

/// Offset of the first byte after a NRRD header (the blank line).
fn nrrd_payload_start(b: &[u8]) -> usize {
    b.windows(2).position(|w| w == b"\n\n").unwrap() + 2
}

#[test]
fn flipped_bits_in_gzip_payloads_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["v.nrrd", "v.nii.gz"] {
        let p = dir.path().join(name);
        // NRRD: gzip is chosen by the writer's default for .nrrd? Write and check which.
        write_volume(&p, &volume()).unwrap();
        let good = std::fs::read(&p).unwrap();
        let v = read_volume(&p, &Default::default()).unwrap();
        assert_eq!(
            v.to_f32().data(),
            volume().to_f32().data(),
            "{name} round trip"
        );
        let start = if name.ends_with(".nrrd") {
            nrrd_payload_start(&good)
        } else {
            0
        };
        let is_gz = good[start..].starts_with(&[0x1f, 0x8b]);
        if !is_gz {
            eprintln!("{name} is not gzip-encoded by default; skipped");
            continue;
        }
        // One bit in the middle of the compressed stream, and one in the CRC of the trailer.
        for at in [start + (good.len() - start) / 2, good.len() - 6] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&p, &bad).unwrap();
            let r = read_volume(&p, &Default::default());
            assert!(
                r.is_err(),
                "{name}: flipped bit at {at} of {} was read",
                good.len()
            );
        }
    }
}

#[test]
fn bytes_after_the_nrrd_payload_are_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.nhdr.nrrd");
    write_volume(&p, &volume()).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    b.extend_from_slice(b"garbage");
    std::fs::write(&p, &b).unwrap();
    let e = read_volume(&p, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("after the declared voxel data") || e.contains("corrupt"),
        "{e}"
    );
}

/// NIfTI scaling that would silently turn every voxel into NaN or infinity, and spacings no
/// scanner has, are errors naming the field.
#[test]
fn nifti_scaling_and_absurd_spacings_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.nii");
    write_volume(&p, &volume()).unwrap();
    let good = std::fs::read(&p).unwrap();
    let patch = |at: usize, v: f32| {
        let mut b = good.clone();
        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        std::fs::write(&p, &b).unwrap();
        read_volume(&p, &Default::default())
    };
    // scl_slope at 112, scl_inter at 116.
    let e = {
        let mut b = good.clone();
        b[112..116].copy_from_slice(&2.0f32.to_le_bytes());
        b[116..120].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&p, &b).unwrap();
        read_volume(&p, &Default::default())
            .unwrap_err()
            .to_string()
    };
    assert!(e.contains("scl_inter"), "{e}");
    let e = patch(112, 1e38).unwrap_err().to_string();
    assert!(e.contains("outside f32"), "{e}");
    // A zero slope means no scaling (NIfTI, nibabel): the voxels read as written.
    let v = patch(112, 0.0).unwrap();
    assert_eq!(v.to_f32().data(), volume().to_f32().data());
    // pixdim[1] (x spacing, in um here) of 1e35: 1e29 m.
    let e = patch(80, 1e35).unwrap_err().to_string();
    assert!(e.contains("outside 0.1 nm to 1 m"), "{e}");
    // NRRD with spacings of 1e297 mm.
    let n = dir.path().join("s.nrrd");
    let mut b = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nspacings: 1e297 1 1\nencoding: raw\n\n".to_vec();
    b.extend_from_slice(&[7u8; 8]);
    std::fs::write(&n, &b).unwrap();
    let e = read_volume(&n, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside 0.1 nm to 1 m"), "{e}");
}
