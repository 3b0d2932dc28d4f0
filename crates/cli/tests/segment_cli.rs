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

/// Segments `grey` with `extra` options and scores it against `gt`; returns (segment summary,
/// score).
fn segment_and_score(
    grey: &Path,
    gt: &Path,
    out: &Path,
    extra: &[&str],
) -> (serde_json::Value, serde_json::Value) {
    let s = run_json(
        bin()
            .arg("segment")
            .arg(grey)
            .arg("--out")
            .arg(out)
            .arg("--json")
            .args(extra),
    );
    let sc = run_json(bin().arg("score").arg(out).arg(gt).arg("--json"));
    (s, sc)
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing in {v}"))
}

#[test]
fn phantom_segment_and_score_end_to_end() {
    // A dense 48 x 256 x 256 phantom (40 grains, 30 % two-lobed, 90 % touching, every grain
    // cut by a face): about 3 s to make and 1-2 s per segmentation in release.
    let dir = tempfile::tempdir().unwrap();
    let ph = dir.path().join("ph");
    run_json(bin().args(["phantom", "--out"]).arg(&ph).args([
        "--shape",
        "48x256x256",
        "--grains",
        "40",
        "--seed",
        "5",
        "--json",
    ]));
    let (grey, gt) = (ph.join("grey.tif"), ph.join("labels.tif"));
    let lab = dir.path().join("lab.tif");
    let (s, sc) = segment_and_score(&grey, &gt, &lab, &[]);
    for key in [
        "n_grains",
        "solid_fraction",
        "threshold",
        "timings_s",
        "n_markers",
        "merged",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}: {s}");
    }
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
    // The same chain with scikit-image's settings (peak_local_max md=10, 6-connected watershed,
    // no merge; bench/segment checks it against scikit-image itself: same grain count, ARI and
    // IoU within 1e-4 on the 90 x 700 x 700 phantom) is the bar the default must meet.
    let sk_lab = dir.path().join("sk.tif");
    let (_, sk) = segment_and_score(
        &grey,
        &gt,
        &sk_lab,
        &[
            "--markers",
            "peaks",
            "--min-distance",
            "10",
            "--connectivity",
            "6",
            "--no-merge",
        ],
    );
    // Measured on this phantom: default 43 grains, ARI 0.97914, mean IoU 0.94475, IoU>0.9
    // 0.900; scikit-image settings 46, 0.97896, 0.93855, 0.875; bare spam (h-maxima, no
    // merge) 47, 0.97912, 0.93013, 0.875. (On seeds 6 and 7 of this small size the default
    // loses mean IoU to the scikit-image settings: see crates/segment/README.md.)
    for k in ["ari", "mean_iou", "frac_iou_gt_09"] {
        assert!(
            f(&sc, k) >= f(&sk, k),
            "default {k} {} below the scikit-image settings {}\n{sc}\n{sk}",
            f(&sc, k),
            f(&sk, k)
        );
    }
    assert!(f(&sc, "foreground_accuracy") > 0.99, "{sc}");
    assert!(f(&sc, "ari") > 0.975, "{sc}");
    assert!(f(&sc, "mean_iou") > 0.93, "{sc}");
    assert!(f(&sc, "frac_iou_gt_09") >= 0.875, "{sc}");
    assert!(s["merged"].as_u64().unwrap() >= 2, "{s}");
    // The bare spam watershed (--no-merge) over-splits: more grains than the default.
    let spam_lab = dir.path().join("spam.tif");
    let (spam, _) = segment_and_score(&grey, &gt, &spam_lab, &["--no-merge"]);
    assert!(
        spam["n_grains"].as_u64().unwrap() > s["n_grains"].as_u64().unwrap(),
        "{spam}\n{s}"
    );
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

/// The issue's quality bar on its own phantom: 90 x 700 x 700, 300 grains, seed 1. About 2
/// minutes for the phantom and 20-60 s per segmentation on 2 cores, hence ignored; run with
/// `cargo test -p grainbreak --release --test segment_cli -- --ignored --nocapture`.
#[test]
#[ignore]
fn issue_phantom_meets_the_scikit_image_bar() {
    let dir = tempfile::tempdir().unwrap();
    let ph = dir.path().join("ph");
    run_json(bin().args(["phantom", "--out"]).arg(&ph).args([
        "--shape",
        "90x700x700",
        "--grains",
        "300",
        "--seed",
        "1",
        "--json",
    ]));
    let lab = dir.path().join("lab.tif");
    let (s, sc) = segment_and_score(&ph.join("grey.tif"), &ph.join("labels.tif"), &lab, &[]);
    eprintln!("{s}\n{sc}");
    // scikit-image 0.26 / scipy 1.17 (bench/segment/run.sh, median 3^3, Otsu, fill holes,
    // EDT, peak_local_max md=10, watershed) on this phantom: ARI 0.98123, mean IoU 0.93550,
    // IoU>0.9 0.84667.
    assert!(f(&sc, "ari") >= 0.98123, "{sc}");
    assert!(f(&sc, "mean_iou") >= 0.93550, "{sc}");
    assert!(f(&sc, "frac_iou_gt_09") >= 0.84667, "{sc}");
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
