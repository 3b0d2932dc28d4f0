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
