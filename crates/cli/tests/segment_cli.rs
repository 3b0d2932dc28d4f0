//! End-to-end tests of `grainbreak segment` and `grainbreak score`.

use grainbreak_volume::{write_labels, write_volume, AnyVolume, Volume};
use std::path::Path;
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
fn phantom_segment_and_score_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let ph = dir.path().join("ph");
    run_json(bin().args(["phantom", "--out"]).arg(&ph).args([
        "--shape",
        "40x128x128",
        "--grains",
        "12",
        "--seed",
        "3",
        "--json",
    ]));
    let lab = dir.path().join("lab.tif");
    let s = run_json(
        bin()
            .arg("segment")
            .arg(ph.join("grey.tif"))
            .arg("--out")
            .arg(&lab)
            .args(["--markers", "peaks", "--min-distance", "6", "--json"]),
    );
    for key in [
        "n_grains",
        "solid_fraction",
        "threshold",
        "timings_s",
        "n_markers",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}: {s}");
    }
    assert!(s["n_grains"].as_u64().unwrap() >= 5);
    let sc = run_json(
        bin()
            .arg("score")
            .arg(&lab)
            .arg(ph.join("labels.tif"))
            .arg("--json"),
    );
    for key in [
        "n_pred",
        "n_gt",
        "count_error",
        "ari",
        "mean_iou",
        "frac_iou_gt_05",
        "frac_iou_gt_09",
        "sa50",
        "msa",
        "f1_50",
        "vi_split",
        "vi_merge",
        "n_split",
        "n_merged",
        "foreground_accuracy",
    ] {
        assert!(sc.get(key).is_some(), "score lacks {key}: {sc}");
    }
    assert!(sc["foreground_accuracy"].as_f64().unwrap() > 0.95, "{sc}");
    assert!(sc["ari"].as_f64().unwrap() > 0.8, "{sc}");
    assert!(sc["mean_iou"].as_f64().unwrap() > 0.75, "{sc}");
    // The written labels carry the input voxel size (20 um phantom default).
    let v = grainbreak_volume::read_volume(&lab, &Default::default()).unwrap();
    assert!(
        (v.spacing_m()[2] - 20e-6).abs() < 1e-9,
        "{:?}",
        v.spacing_m()
    );
    // Scoring a volume against itself is perfect; 2D slice scoring works.
    let me = run_json(
        bin()
            .arg("score")
            .arg(&lab)
            .arg(&lab)
            .args(["--json", "--slice", "20"]),
    );
    assert_eq!(me["ari"].as_f64().unwrap(), 1.0);
    assert_eq!(me["sa50"].as_f64().unwrap(), 1.0);
    assert_eq!(me["slice"].as_u64().unwrap(), 20);
}

fn write_u16(path: &Path, shape: [usize; 3], data: Vec<u16>) {
    let v = Volume::new(shape, [1e-5; 3], data).unwrap();
    write_volume(path, &AnyVolume::U16(v)).unwrap();
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let c = dir.path().join("const.tif");
    write_u16(&c, [4, 8, 8], vec![1000; 256]);
    let out = bin()
        .arg("segment")
        .arg(&c)
        .arg("--out")
        .arg(dir.path().join("o.tif"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("constant"), "{err}");
    assert!(!dir.path().join("o.tif").exists());
    // A manual threshold on the same volume is fine: everything solid is one grain.
    let s = run_json(
        bin()
            .arg("segment")
            .arg(&c)
            .arg("--out")
            .arg(dir.path().join("o.tif"))
            .args(["--threshold", "10", "--json"]),
    );
    assert_eq!(s["n_grains"].as_u64().unwrap(), 1);
    assert!(!s["warnings"].as_array().unwrap().is_empty());
    // Missing file, bad option values, shape mismatch in score.
    let out = bin()
        .args(["segment", "/nonexistent.tif", "--out", "/tmp/x.tif"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let out = bin()
        .arg("segment")
        .arg(&c)
        .arg("--out")
        .arg(dir.path().join("p.tif"))
        .args(["--median-size", "4"])
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("median size"));
    let a = dir.path().join("a.tif");
    let b = dir.path().join("b.tif");
    write_labels(
        &a,
        &Volume::new([2, 4, 4], [1e-5; 3], vec![1u32; 32]).unwrap(),
    )
    .unwrap();
    write_labels(
        &b,
        &Volume::new([2, 4, 5], [1e-5; 3], vec![1u32; 40]).unwrap(),
    )
    .unwrap();
    let out = bin().arg("score").arg(&a).arg(&b).output().unwrap();
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("differ in shape")
    );
}

#[test]
fn real_furan_sand_crop_if_present() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/furan-sand-ct");
    let crop = data.join("crop_gray_z0-96_y160-352_x160-352.tif");
    if !crop.exists() {
        eprintln!("skipping: {} not present", crop.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let lab = dir.path().join("furan.tif");
    let s = run_json(
        bin()
            .arg("segment")
            .arg(&crop)
            .arg("--out")
            .arg(&lab)
            .arg("--json"),
    );
    assert!(s["n_grains"].as_u64().unwrap() > 20, "{s}");
    for z in 0..3 {
        let gt = data.join(format!("full_slices/masks_gt_CT00{}.png", z + 1));
        let sc = run_json(bin().arg("score").arg(&lab).arg(&gt).args([
            "--slice",
            &z.to_string(),
            "--gt-crop",
            "160:352,160:352",
            "--json",
        ]));
        assert!(sc["gt_is_mask"].as_bool().unwrap());
        // Measured: 0.902 / 0.899 / 0.909 with the defaults; the author's Otsu masks reach
        // 0.917 / 0.911 / 0.908 on this crop (92.3-92.6 % on the full slices, whose outside
        // of the sample cylinder is trivially pore).
        assert!(
            sc["foreground_accuracy"].as_f64().unwrap() > 0.89,
            "slice {z}: {sc}"
        );
    }
}
