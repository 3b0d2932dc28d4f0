//! Issue 16: the hostile inputs found by bench/hostile/sweep.py, each made here and run through
//! the CLI. Every one must end in a clean `error:` (exit 1, no panic) with its input untouched.

mod common;

use std::path::Path;
use std::process::{Command, Output};

fn gb(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// The run failed cleanly: exit 1, an `error:` line, no panic; returns stderr.
fn clean_error(o: &Output) -> String {
    let e = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(1), "exit {:?}: {e}", o.status);
    assert!(e.contains("error:"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    e
}

fn phantom(dir: &Path) {
    let o = gb(
        &[
            "phantom", "--out", "ph", "--shape", "16x48x48", "--grains", "6", "--seed", "3",
        ],
        dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn outputs_never_replace_inputs() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    phantom(dir);
    let grey = std::fs::read(dir.join("ph/grey.tif")).unwrap();
    // The JSON summary of segment pointed at its input volume.
    let e = clean_error(&gb(
        &[
            "segment",
            "ph/grey.tif",
            "--out",
            "s.tif",
            "--summary",
            "ph/grey.tif",
        ],
        dir,
    ));
    assert!(e.contains("is the input"), "{e}");
    assert_eq!(std::fs::read(dir.join("ph/grey.tif")).unwrap(), grey);
    // measure of a mesh whose --meshes folder holds it (grain_1.stl would be rewritten).
    common::box_stl(&dir.join("grain_1.stl"), [0.0; 3], [0.5, 0.4, 0.3], false);
    let mesh = std::fs::read(dir.join("grain_1.stl")).unwrap();
    let e = clean_error(&gb(
        &[
            "measure",
            "grain_1.stl",
            "--out",
            "m.csv",
            "--meshes",
            ".",
            "--mesh-unit",
            "1mm",
        ],
        dir,
    ));
    assert!(e.contains("inside the output folder"), "{e}");
    assert_eq!(std::fs::read(dir.join("grain_1.stl")).unwrap(), mesh);
    // crush reading its configuration from the folder it writes summary.json into.
    std::fs::create_dir_all(dir.join("o")).unwrap();
    std::fs::write(dir.join("o/summary.json"), "n_blocks = 20\n").unwrap();
    let e = clean_error(&gb(
        &[
            "crush",
            "grain_1.stl",
            "--mesh-unit",
            "1mm",
            "--out",
            "o",
            "--config",
            "o/summary.json",
        ],
        dir,
    ));
    assert!(e.contains("inside the output folder"), "{e}");
    assert_eq!(
        std::fs::read_to_string(dir.join("o/summary.json")).unwrap(),
        "n_blocks = 20\n"
    );
}

#[test]
fn grains_in_the_wrong_unit_are_refused_before_crushing() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    // A 1e-12 m cube ran into max_steps with a 0 N peak (279 s); a 1e6 m cube gave 184 MPa.
    for (h, name) in [(0.5e-12, "tiny.stl"), (0.5e6, "huge.stl")] {
        common::box_stl(&dir.join(name), [0.0; 3], [h; 3], false);
        let e = clean_error(&gb(
            &[
                "crush",
                name,
                "--mesh-unit",
                "1m",
                "--out",
                "o",
                "--blocks",
                "20",
            ],
            dir,
        ));
        assert!(e.contains("outside 1 um to 1 m"), "{name}: {e}");
    }
}

#[test]
fn absurd_lengths_and_all_failed_counts_are_errors() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    phantom(dir);
    // 1e-300 m overflowed the phantom's packing grid ("capacity overflow").
    let e = clean_error(&gb(
        &[
            "phantom",
            "--out",
            "p2",
            "--shape",
            "16x48x48",
            "--voxel-size=1e-300",
        ],
        dir,
    ));
    assert!(e.contains("under 0.1 nm"), "{e}");
    assert!(!dir.join("p2/grey.tif").exists());
    clean_error(&gb(&["info", "ph/grey.tif", "--voxel-size=1e-300"], dir));
    // One box size: no label can be counted, and that is an error, not exit 0.
    let e = clean_error(&gb(&["fractal", "ph/labels.tif", "--sizes", "2"], dir));
    assert!(e.contains("no object could be box-counted"), "{e}");
}

/// A 16x16x8 u16 volume written by grainbreak, then patched.
fn written(dir: &Path, name: &str) -> Vec<u8> {
    let v = grainbreak_volume::AnyVolume::U16(
        grainbreak_volume::Volume::new([8, 16, 16], [1e-5; 3], vec![7u16; 2048]).unwrap(),
    );
    let p = dir.join(name);
    grainbreak_volume::write_volume(&p, &v).unwrap();
    std::fs::read(&p).unwrap()
}

#[test]
fn impossible_declared_spacings_are_errors() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let nii = written(dir, "v.nii");
    // pixdim[1] at byte 80: 0, negative, NaN, infinite.
    for (k, v) in [0.0f32, -20.0, f32::NAN, f32::INFINITY]
        .into_iter()
        .enumerate()
    {
        let mut b = nii.clone();
        b[80..84].copy_from_slice(&v.to_le_bytes());
        let name = format!("p{k}.nii");
        std::fs::write(dir.join(&name), &b).unwrap();
        let e = clean_error(&gb(&["info", &name], dir));
        assert!(e.contains("--voxel-size"), "{v}: {e}");
        // The override still reads it.
        let o = gb(&["info", &name, "--voxel-size", "20um"], dir);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let nrrd = |fields: &str| {
        let mut b =
            format!("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n{fields}\n")
                .into_bytes();
        b.extend_from_slice(&[1u8; 8]);
        b
    };
    for (k, f) in [
        "spacings: -0.02 0.02 0.02\n",
        "spacings: 0 0 0\n",
        "spacings: a b c\n",
        "space directions: (1,0 (0,1,0) (0,0,1)\n",
        "line skip: 99999999\n",
    ]
    .into_iter()
    .enumerate()
    {
        let name = format!("n{k}.nrrd");
        std::fs::write(dir.join(&name), nrrd(f)).unwrap();
        clean_error(&gb(&["info", &name], dir));
    }
    // NaN is NRRD's "unknown": a volume without a voxel size, with the warning.
    std::fs::write(dir.join("nan.nrrd"), nrrd("spacings: nan nan nan\n")).unwrap();
    let o = gb(&["info", "nan.nrrd"], dir);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("carries no voxel size"));
}

#[test]
fn short_tiff_strips_are_an_error() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let mut b = written(dir, "v.tif");
    // The first StripByteCounts entry (tag 279) of the first page: a LONG or SHORT count
    // stored in the entry itself when the page has one strip; shrink it to 3 bytes.
    let ifd = u32::from_le_bytes(b[4..8].try_into().unwrap()) as usize;
    let n = u16::from_le_bytes(b[ifd..ifd + 2].try_into().unwrap()) as usize;
    let mut patched = false;
    for i in 0..n {
        let e = ifd + 2 + 12 * i;
        let tag = u16::from_le_bytes(b[e..e + 2].try_into().unwrap());
        let count = u32::from_le_bytes(b[e + 4..e + 8].try_into().unwrap());
        if tag == 279 && count == 1 {
            let ty = u16::from_le_bytes(b[e + 2..e + 4].try_into().unwrap());
            if ty == 3 {
                b[e + 8..e + 10].copy_from_slice(&3u16.to_le_bytes());
            } else {
                b[e + 8..e + 12].copy_from_slice(&3u32.to_le_bytes());
            }
            patched = true;
        }
    }
    assert!(patched, "the writer's first page has one strip");
    std::fs::write(dir.join("short.tif"), &b).unwrap();
    let e = clean_error(&gb(&["info", "short.tif"], dir));
    assert!(e.contains("strips hold 3 bytes"), "{e}");
}
