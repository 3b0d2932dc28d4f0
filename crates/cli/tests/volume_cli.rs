//! End-to-end: `info`, `convert`, `phantom` through the real binary, including bad input.

use grainbreak_volume::{write_labels, Volume};
use std::path::Path;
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
        "{args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn fails(args: &[&str], needle: &str) {
    let o = gb(args);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} should fail");
    assert!(
        e.contains(needle),
        "{args:?}: stderr `{e}` lacks `{needle}`"
    );
    assert!(!e.contains("panicked"), "{args:?} panicked: {e}");
}

#[test]
fn phantom_info_convert_chain() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("ph");
    let s = ok(&[
        "phantom",
        "--out",
        out.to_str().unwrap(),
        "--shape",
        "32x64x64",
        "--grains",
        "12",
        "--seed",
        "5",
        "--json",
    ]);
    let j: serde_json::Value = serde_json::from_str(s.trim()).unwrap();
    assert!(j["n_grains"].as_u64().unwrap() >= 8);
    for f in ["grey.tif", "labels.tif", "grains.csv"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out.join("grains.csv")).unwrap();
    assert!(csv.starts_with("label,volume_m3,area_m2,d_eq_m,a_m,b_m,c_m,ei,fi,si"));

    let grey = out.join("grey.tif");
    let info: serde_json::Value =
        serde_json::from_str(ok(&["info", grey.to_str().unwrap(), "--json"]).trim()).unwrap();
    assert_eq!(info["shape"], serde_json::json!([32, 64, 64]));
    assert_eq!(info["dtype"], "u16");
    let sp = info["spacing_m"].as_array().unwrap();
    assert!((sp[0].as_f64().unwrap() - 20e-6).abs() < 1e-12);
    for k in ["min", "max", "mean"] {
        assert!(info[k].is_number(), "{k}");
    }

    // TIFF -> NRRD -> raw -> TIFF keeps every voxel.
    let nrrd = d.path().join("g.nrrd");
    let raw = d.path().join("g.raw");
    let back = d.path().join("back.tif");
    ok(&["convert", grey.to_str().unwrap(), nrrd.to_str().unwrap()]);
    ok(&[
        "convert",
        nrrd.to_str().unwrap(),
        raw.to_str().unwrap(),
        "--out-endian",
        "big",
    ]);
    ok(&[
        "convert",
        raw.to_str().unwrap(),
        back.to_str().unwrap(),
        "--shape",
        "32x64x64",
        "--dtype",
        "u16",
        "--endian",
        "big",
        "--voxel-size",
        "20um",
    ]);
    let a: serde_json::Value =
        serde_json::from_str(ok(&["info", back.to_str().unwrap(), "--json"]).trim()).unwrap();
    assert_eq!(a["mean"], info["mean"]);
    assert_eq!(a["max"], info["max"]);

    // Override of the voxel size.
    let o: serde_json::Value = serde_json::from_str(
        ok(&[
            "info",
            grey.to_str().unwrap(),
            "--json",
            "--voxel-size",
            "5um",
        ])
        .trim(),
    )
    .unwrap();
    assert!((o["spacing_m"][2].as_f64().unwrap() - 5e-6).abs() < 1e-15);
    assert_eq!(o["spacing_source"], "override");
}

#[test]
fn bad_input_exits_nonzero_with_a_message() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    std::fs::write(p("short.raw"), vec![0u8; 100]).unwrap();
    fails(
        &[
            "info",
            &p("short.raw"),
            "--shape",
            "10x10x10",
            "--dtype",
            "u8",
        ],
        "needs 1000 bytes",
    );
    fails(
        &["info", &p("short.raw"), "--shape", "10x10", "--dtype", "u8"],
        "ZxYxX",
    );
    fails(
        &[
            "info",
            &p("short.raw"),
            "--shape",
            "10x10x1",
            "--dtype",
            "i64",
        ],
        "--dtype",
    );
    fails(&["info", &p("short.raw")], "--shape");
    fails(&["info", &p("nothere.tif")], "nothere.tif");
    std::fs::write(p("bad.tif"), b"II*\0\xff\xff\xff\x7f garbage").unwrap();
    fails(&["info", &p("bad.tif")], "bad.tif");
    std::fs::write(p("ok.raw"), vec![0u8; 8]).unwrap();
    fails(
        &[
            "info",
            &p("ok.raw"),
            "--shape",
            "2x2x2",
            "--dtype",
            "u8",
            "--voxel-size=-3um",
        ],
        "positive",
    );
    fails(
        &[
            "convert",
            &p("ok.raw"),
            "/nonexistent-dir/x.tif",
            "--shape",
            "2x2x2",
            "--dtype",
            "u8",
        ],
        "does not exist",
    );
    fails(
        &["phantom", "--out", &p("ph"), "--grains", "0"],
        "grain count",
    );
    fails(
        &["phantom", "--out", &p("ph"), "--shape", "0x10x10"],
        "zero",
    );
    fails(
        &[
            "phantom",
            "--out",
            "/proc/forbidden/ph",
            "--shape",
            "16x16x16",
            "--grains",
            "2",
        ],
        "forbidden",
    );
    assert!(!Path::new(&p("ph")).join("grey.tif").exists());
}

/// Issue 16 item 1: an output that is (or resolves to) an input is refused before anything
/// is written, and the input is left byte for byte as it was.
#[test]
fn outputs_never_overwrite_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let tif = dir.path().join("labels.tif");
    let v = Volume::new([4, 8, 8], [1e-5; 3], vec![1u32; 256]).unwrap();
    write_labels(&tif, &v).unwrap();
    let before = std::fs::read(&tif).unwrap();
    let link = dir.path().join("link.tif");
    std::os::unix::fs::symlink(&tif, &link).unwrap();
    let t = tif.to_str().unwrap();
    let dotted = format!("{}/./labels.tif", dir.path().display());
    for args in [
        vec!["measure", t, "--out", t],
        vec!["measure", t, "--out", link.to_str().unwrap()],
        vec!["measure", t, "--out", &dotted],
        vec!["measure", t, "--grey", t, "--out", t],
        vec!["segment", t, "--out", t],
        vec!["stitch", t, "--out", t],
        vec!["convert", t, t],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_grainbreak"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("refusing to overwrite"), "{args:?}: {err}");
        assert_eq!(
            std::fs::read(&tif).unwrap(),
            before,
            "{args:?} changed the input"
        );
    }
}

/// Issue 16 item 6: parameters that ran for minutes are refused at once with their range.
#[test]
fn absurd_parameters_are_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    std::fs::write(&csv, "sigma_f_mpa\n10\n12\n14\n15\n18\n20\n").unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "timestep_safety = 1e-30\n").unwrap();
    let stl = dir.path().join("none.stl");
    let out = dir.path().join("o");
    let (c, s, p, o) = (
        cfg.to_str().unwrap(),
        stl.to_str().unwrap(),
        csv.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    for (args, want) in [
        (
            vec![
                "phantom", "--out", o, "--shape", "16x16x16", "--grains", "100000",
            ],
            "does not fit",
        ),
        (
            vec!["crush", s, "--out", o, "--threads", "5000"],
            "--threads 5000 is outside",
        ),
        (
            vec!["crush", s, "--out", o, "--config", c],
            "timestep_safety",
        ),
        (
            vec!["weibull", p, "--method", "lsq", "--bootstrap", "1000000000"],
            "at most 100000",
        ),
    ] {
        let t = std::time::Instant::now();
        let r = gb(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(
            t.elapsed().as_secs_f64() < 5.0,
            "{args:?} took {:?}",
            t.elapsed()
        );
    }
}

/// Issue 16 item 3: raw shapes and headers whose byte count wraps around 64 bits are errors,
/// not 4.6e18-voxel volumes or panics.
#[test]
fn raw_sizes_that_overflow_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("r.raw");
    std::fs::write(&raw, b"12345678").unwrap();
    let r = raw.to_str().unwrap();
    for extra in [
        vec![
            "--shape",
            "1x2x2305843009213693952",
            "--dtype",
            "f32",
            "--header-bytes",
            "8",
        ],
        vec![
            "--shape",
            "1x2x2305843009213693952",
            "--dtype",
            "f32",
            "--header-bytes",
            "8",
            "--endian",
            "big",
        ],
        vec![
            "--shape",
            "1x1x8",
            "--dtype",
            "u8",
            "--header-bytes",
            "18446744073709551615",
        ],
    ] {
        let mut args = vec!["info", r];
        args.extend(extra.iter().copied());
        let o = gb(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("does not fit in 64 bits"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
