//! End-to-end tests of `grainbreak stitch`: per-slice labels drawn from the phantom's truth are
//! stitched back and scored with `grainbreak score`.

use grainbreak_segment::stitch::label_slice_components;
use grainbreak_volume::phantom::{generate, PhantomParams};
use grainbreak_volume::{write_labels, Volume};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
}

fn run_json(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().expect("run grainbreak");
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    let s = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        s.trim().lines().count(),
        1,
        "--json must print exactly one line: {s}"
    );
    serde_json::from_str(s.trim()).unwrap()
}

#[test]
fn phantom_slices_stitch_and_score() {
    let dir = tempfile::tempdir().unwrap();
    let ph = generate(&PhantomParams {
        shape: [40, 80, 80],
        n_grains: 20,
        seed: 11,
        ..PhantomParams::default()
    })
    .unwrap();
    let shape = ph.labels.shape();
    let sl = label_slice_components(ph.labels.data(), shape, false).unwrap();
    let slices = dir.path().join("slices.tif");
    write_labels(
        &slices,
        &Volume::new(shape, ph.labels.spacing_m(), sl).unwrap(),
    )
    .unwrap();
    let gt = dir.path().join("gt.tif");
    write_labels(&gt, &ph.labels).unwrap();
    for refine in [false, true] {
        let out = dir.path().join(format!("stitched{refine}.tif"));
        let mut c = bin();
        c.arg("stitch")
            .arg(&slices)
            .arg("--out")
            .arg(&out)
            .arg("--json");
        if refine {
            c.arg("--refine");
        }
        let j = run_json(&mut c);
        for key in [
            "n_grains",
            "n_sections",
            "links",
            "gaps_closed",
            "objects_dropped",
            "sections_per_slice",
            "grains_per_slice",
            "options",
        ] {
            assert!(j.get(key).is_some(), "report lacks {key}: {j}");
        }
        assert_eq!(j["sections_per_slice"].as_array().unwrap().len(), 40);
        assert_eq!(j["refined"], refine);
        let sc = run_json(
            bin()
                .arg("score")
                .arg(&out)
                .arg(&gt)
                .arg("--gt-labels")
                .arg("--json"),
        );
        let (ari, sa50, err) = (
            sc["ari"].as_f64().unwrap(),
            sc["sa50"].as_f64().unwrap(),
            sc["count_error"].as_i64().unwrap(),
        );
        eprintln!(
            "refine {refine}: ARI {ari:.4} SA50 {sa50:.4} count error {err} of {}",
            sc["n_gt"]
        );
        assert!(ari > 0.95 && sa50 > 0.8 && err.abs() <= 3, "{sc}");
    }
    // Text mode says what it did.
    let out = bin()
        .arg("stitch")
        .arg(&slices)
        .arg("--out")
        .arg(dir.path().join("t.nrrd"))
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("grains from"));
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("one.tif");
    write_labels(
        &one,
        &Volume::new([1, 4, 4], [1e-5; 3], vec![1u32; 16]).unwrap(),
    )
    .unwrap();
    let two = dir.path().join("two.tif");
    write_labels(
        &two,
        &Volume::new([2, 4, 4], [1e-5; 3], vec![1u32; 32]).unwrap(),
    )
    .unwrap();
    let o = dir.path().join("o.tif");
    let cases: Vec<(Vec<std::ffi::OsString>, &str)> = vec![
        (vec![one.clone().into()], "at least 2"),
        (vec![dir.path().join("missing.tif").into()], "missing.tif"),
        (
            vec![two.clone().into(), "--min-overlap".into(), "2".into()],
            "min_overlap",
        ),
        (
            vec![two.clone().into(), "--max-gap".into(), "50".into()],
            "max_gap",
        ),
        (
            vec![two.clone().into(), "--min-z".into(), "0".into()],
            "min_z",
        ),
        (
            vec![
                two.clone().into(),
                "--attach-cap-ratio".into(),
                "1.5".into(),
            ],
            "attach_cap_ratio",
        ),
    ];
    for (args, needle) in cases {
        let out = bin()
            .arg("stitch")
            .args(&args)
            .arg("--out")
            .arg(&o)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(needle),
            "{args:?}: stderr lacks `{needle}`: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!o.exists());
}
