//! Zarr through the CLI: a TIFF stack streamed into OME-Zarr and back unchanged, and the
//! per-grain measurement of a Zarr label volume (grain by grain from the store, also chosen by
//! itself under a small --memory-limit) equal to the in-memory table, byte for byte.

use std::process::Command;

fn gb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args)
        .output()
        .expect("run grainbreak")
}

fn ok(args: &[&str]) -> String {
    let o = gb(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn zarr_convert_and_streamed_measure_equal_the_in_memory_results() {
    let t = tempfile::tempdir().unwrap();
    let p = |n: &str| t.path().join(n).to_str().unwrap().to_string();
    ok(&[
        "phantom",
        "--out",
        &p("ph"),
        "--shape",
        "40x96x96",
        "--grains",
        "12",
        "--seed",
        "2",
    ]);
    let (grey, labels) = (p("ph/grey.tif"), p("ph/labels.tif"));
    // TIFF -> Zarr (streamed) -> TIFF: the same voxels and voxel size.
    let err = ok(&["convert", &grey, &p("g.zarr")]);
    assert!(err.contains("streamed"), "{err}");
    ok(&["convert", &p("g.zarr"), &p("g2.tif")]);
    let a =
        grainbreak_volume::read_volume(std::path::Path::new(&grey), &Default::default()).unwrap();
    let b = grainbreak_volume::read_volume(std::path::Path::new(&p("g2.tif")), &Default::default())
        .unwrap();
    assert_eq!(a.spacing_m(), b.spacing_m());
    match (&a, &b) {
        (grainbreak_volume::AnyVolume::U16(x), grainbreak_volume::AnyVolume::U16(y)) => {
            assert_eq!(x.data(), y.data())
        }
        _ => panic!("type changed"),
    }
    // Measurement: in memory from TIFF, streamed from Zarr, and streamed by the memory limit.
    ok(&["convert", &labels, &p("l.zarr")]);
    ok(&["measure", &labels, "--out", &p("mem.csv")]);
    ok(&[
        "measure",
        &p("l.zarr"),
        "--out",
        &p("stream.csv"),
        "--stream",
    ]);
    let err = ok(&[
        "--memory-limit",
        "100KB",
        "measure",
        &p("l.zarr"),
        "--out",
        &p("auto.csv"),
    ]);
    assert!(err.contains("grain by grain"), "{err}");
    let mem = std::fs::read_to_string(p("mem.csv")).unwrap();
    assert!(mem.lines().count() > 5);
    assert_eq!(mem, std::fs::read_to_string(p("stream.csv")).unwrap());
    assert_eq!(mem, std::fs::read_to_string(p("auto.csv")).unwrap());
    // What the streamed path cannot do is refused with a reason.
    let o = gb(&["measure", &labels, "--out", &p("x.csv"), "--stream"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("Zarr"));
    let o = gb(&[
        "measure",
        &p("l.zarr"),
        "--out",
        &p("x.csv"),
        "--stream",
        "--grey",
        &grey,
    ]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--grey"));
}
