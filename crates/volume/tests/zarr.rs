//! Zarr volumes: round trips of every type with the voxel size, chunk-unaligned shapes, the
//! streamed TIFF -> Zarr write, OME-Zarr 0.4 metadata (multiscales at the top of a group),
//! atomic replacement, and corrupt or oversized inputs as errors.

use grainbreak_volume::io::zarr::{read_zarr, write_zarr, write_zarr_from_slices};
use grainbreak_volume::io::{read_volume, write_volume, ReadOptions, TiffPages};
use grainbreak_volume::{AnyVolume, Volume};

fn ramp<T: Copy>(n: usize, f: impl Fn(usize) -> T) -> Vec<T> {
    (0..n).map(f).collect()
}

#[test]
fn every_type_round_trips_with_its_spacing() {
    let t = tempfile::tempdir().unwrap();
    // 37 slices and 300 x 270: not multiples of the 32 x 256 x 256 chunks.
    let shape = [37, 300, 270];
    let n = shape.iter().product::<usize>();
    let sp = [2e-5, 1e-5, 1.5e-5];
    let vols = [
        AnyVolume::U8(Volume::new(shape, sp, ramp(n, |i| (i * 7 % 251) as u8)).unwrap()),
        AnyVolume::U16(Volume::new(shape, sp, ramp(n, |i| (i * 31 % 65521) as u16)).unwrap()),
        AnyVolume::U32(
            Volume::new(shape, sp, ramp(n, |i| (i * 2654435761 % 4294967291) as u32)).unwrap(),
        ),
        AnyVolume::F32(Volume::new(shape, sp, ramp(n, |i| i as f32 * 0.37 - 5.0)).unwrap()),
    ];
    for v in &vols {
        let p = t.path().join(format!("v_{}.zarr", v.dtype()));
        write_volume(&p, v).unwrap();
        let (back, spacing) = read_zarr(&p).unwrap();
        assert_eq!(back.dtype(), v.dtype());
        assert_eq!(back.shape(), shape);
        let s = spacing.expect("OME scale read back");
        for k in 0..3 {
            assert!((s[k] - sp[k]).abs() < 1e-15, "{s:?}");
        }
        match (v, &back) {
            (AnyVolume::U8(a), AnyVolume::U8(b)) => assert_eq!(a.data(), b.data()),
            (AnyVolume::U16(a), AnyVolume::U16(b)) => assert_eq!(a.data(), b.data()),
            (AnyVolume::U32(a), AnyVolume::U32(b)) => assert_eq!(a.data(), b.data()),
            (AnyVolume::F32(a), AnyVolume::F32(b)) => assert_eq!(a.data(), b.data()),
            _ => unreachable!(),
        }
        // Through the generic reader, the spacing comes from the file.
        let g = read_volume(&p, &ReadOptions::default()).unwrap();
        assert_eq!(g.spacing_m(), back.spacing_m());
    }
}

#[test]
fn a_tiff_stack_streams_into_zarr_unchanged() {
    let t = tempfile::tempdir().unwrap();
    let shape = [70, 64, 80];
    let n = shape.iter().product::<usize>();
    let v = AnyVolume::U16(Volume::new(shape, [5e-6; 3], ramp(n, |i| (i % 60000) as u16)).unwrap());
    let tif = t.path().join("s.tif");
    write_volume(&tif, &v).unwrap();
    let mut pages = TiffPages::open(&tif).unwrap();
    assert_eq!(pages.shape, shape);
    let z = t.path().join("s.zarr");
    write_zarr_from_slices(&z, shape, pages.dtype, [5e-6; 3], &mut pages).unwrap();
    let (back, _) = read_zarr(&z).unwrap();
    match (&v, &back) {
        (AnyVolume::U16(a), AnyVolume::U16(b)) => assert_eq!(a.data(), b.data()),
        _ => panic!("type changed"),
    }
}

#[test]
fn ome_zarr_04_group_metadata_give_the_voxel_size() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("g.zarr");
    let v = AnyVolume::U8(Volume::new([3, 4, 5], [1e-6; 3], vec![9u8; 60]).unwrap());
    write_zarr(&p, &v).unwrap();
    // Rewrite the group's attributes the 0.4 way: multiscales at the top, millimetres.
    let meta = p.join("zarr.json");
    let mut j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
    j["attributes"] = serde_json::json!({"multiscales": [{
        "version": "0.4",
        "axes": [{"name": "z", "type": "space", "unit": "millimeter"},
                 {"name": "y", "type": "space", "unit": "millimeter"},
                 {"name": "x", "type": "space", "unit": "millimeter"}],
        "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [0.01, 0.02, 0.02]}]}]
    }]});
    std::fs::write(&meta, j.to_string()).unwrap();
    let (_, s) = read_zarr(&p).unwrap();
    let s = s.unwrap();
    assert!(
        (s[0] - 1e-5).abs() < 1e-18 && (s[2] - 2e-5).abs() < 1e-18,
        "{s:?}"
    );
}

#[test]
fn rewriting_replaces_the_folder_whole() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("r.zarr");
    let a = AnyVolume::U8(Volume::new([40, 8, 8], [1e-6; 3], vec![1u8; 2560]).unwrap());
    write_zarr(&p, &a).unwrap();
    let b = AnyVolume::U8(Volume::new([2, 8, 8], [1e-6; 3], vec![2u8; 128]).unwrap());
    write_zarr(&p, &b).unwrap();
    let (back, _) = read_zarr(&p).unwrap();
    assert_eq!(back.shape(), [2, 8, 8]);
    // No temporary folders are left beside it.
    let left: Vec<_> = std::fs::read_dir(t.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
}

#[test]
fn corrupt_or_oversized_zarr_is_an_error() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("c.zarr");
    let v = AnyVolume::U16(Volume::new([4, 16, 16], [1e-6; 3], vec![3u16; 1024]).unwrap());
    write_zarr(&p, &v).unwrap();
    // A chunk cut short.
    let chunk = p.join("0").join("c").join("0").join("0").join("0");
    let bytes = std::fs::read(&chunk).unwrap();
    std::fs::write(&chunk, &bytes[..bytes.len() / 2]).unwrap();
    assert!(read_zarr(&p).is_err());
    // Metadata that is not JSON.
    std::fs::write(p.join("0").join("zarr.json"), b"{not json").unwrap();
    assert!(read_zarr(&p).is_err());
    // A declared shape far beyond the memory budget is refused before anything is read.
    let big = t.path().join("big.zarr");
    write_zarr(&big, &v).unwrap();
    let meta = big.join("0").join("zarr.json");
    let mut j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
    j["shape"] = serde_json::json!([100000, 100000, 100000]);
    std::fs::write(&meta, j.to_string()).unwrap();
    let e = read_zarr(&big).unwrap_err().to_string();
    assert!(e.contains("memory budget"), "{e}");
}

#[test]
fn a_box_read_in_pieces_equals_the_box_read_whole() {
    // 70 x 300 x 40 u32 labels: more than two stored chunks along z (32) and y (256), so
    // pieces cross chunk boundaries in both, with ragged ends.
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("l.zarr");
    let shape = [70, 300, 40];
    let data = ramp(70 * 300 * 40, |i| {
        (i as u32).wrapping_mul(2_654_435_761) >> 8
    });
    let v = Volume::new(shape, [1e-5; 3], data).unwrap();
    write_zarr(&p, &AnyVolume::U32(v)).unwrap();
    let z = grainbreak_volume::io::zarr::ZarrLabels::open(&p).unwrap();
    for (lo, hi) in [
        ([0, 0, 0], [69, 299, 39]),
        ([5, 17, 3], [66, 290, 30]),
        ([31, 255, 0], [33, 257, 39]),
        ([40, 0, 7], [40, 299, 7]),
    ] {
        let whole = z.read_box(lo, hi).unwrap();
        for piece in [1, 4_000, 100_000, 1 << 30] {
            let parts = z.read_box_in_pieces(lo, hi, piece).unwrap();
            assert_eq!(parts, whole, "box {lo:?}..={hi:?}, pieces of {piece} bytes");
        }
    }
    assert!(z.read_box_in_pieces([0, 0, 0], [70, 0, 0], 1000).is_err());
}
