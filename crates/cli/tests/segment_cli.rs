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
    // The default threshold reports what it was chosen from, and is what it says it is.
    let sl = &s["surface"];
    let (pore, solid, level) = (f(sl, "pore_level"), f(sl, "solid_level"), f(sl, "level"));
    assert!(pore < f(sl, "otsu") && f(sl, "otsu") < solid, "{sl}");
    assert!(
        level > 0.3 && level < 0.5 && !sl["level_given"].as_bool().unwrap(),
        "{sl}"
    );
    assert!(
        (f(&s, "threshold") - (pore + level * (solid - pore))).abs() < 1e-6,
        "{s}"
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
    // Measured on this phantom (2026-12-25, the saddle-merge default): default 42 grains, ARI
    // 0.97863, mean IoU 0.94032, IoU>0.9 0.925, SA50 0.907 (saddle ratio 0.799 from band
    // density 0.52); scikit-image settings 47, 0.97857, 0.92834, 0.875, 0.851; spam's chain
    // (h-maxima, spam merge 0.7; the default until then) 42, 0.97883, 0.95173, 0.925, 0.952;
    // the default markers without a merge 130 grains.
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
    // The saddle merge says what ratio it chose from what, and merged what the summary counts.
    let sd = &s["saddle"];
    assert_eq!(s["merge_saddle"], "auto", "{s}");
    assert!(!sd["given"].as_bool().unwrap(), "{sd}");
    assert!(f(sd, "ratio") >= 0.75 && f(sd, "ratio") <= 0.98, "{sd}");
    assert_eq!(sd["merged"], s["merged"], "{s}");
    let (pairs, contact, band) = (f(sd, "pairs"), f(sd, "contact_pairs"), f(sd, "band_pairs"));
    assert!(contact >= 30.0 && contact + band <= pairs, "{sd}");
    let q = (f(sd, "band_pairs_resolved") / 0.4) / (contact / 0.55);
    assert!((f(sd, "band_density") - q).abs() < 1e-9, "{sd}");
    // A given ratio is used as given.
    let given_lab = dir.path().join("given.tif");
    let (g, _) = segment_and_score(&grey, &gt, &given_lab, &["--merge-saddle", "0.9"]);
    assert_eq!(g["saddle"]["ratio"].as_f64(), Some(0.9), "{g}");
    assert_eq!(g["saddle"]["given"].as_bool(), Some(true), "{g}");
    // `off` is no saddle merge: no `saddle` record and more grains than the default.
    let (off, _) = segment_and_score(&grey, &gt, &given_lab, &["--merge-saddle", "off"]);
    assert!(
        off["saddle"].is_null() && off["merge_saddle"].is_null(),
        "{off}"
    );
    assert!(
        off["n_grains"].as_u64() > s["n_grains"].as_u64(),
        "{off}\n{s}"
    );
    // The bare watershed of the default markers (--no-merge) over-splits: more grains.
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
    // A saddle ratio outside (0, 1] or not a number is refused before anything is read.
    for bad in ["1.5", "0", "nan", "often"] {
        let out = bin()
            .arg("segment")
            .arg(&c)
            .arg("--out")
            .arg(dir.path().join("p.tif"))
            .args(["--merge-saddle", bad])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "--merge-saddle {bad}: {err}");
        assert!(
            err.contains("--merge-saddle") && err.contains("auto"),
            "{err}"
        );
        assert!(!dir.path().join("p.tif").exists());
    }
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

/// The real-sand bar of issue 3 on `shared/data/furan-sand-ct` (skipped when absent): the crop
/// segmented with the defaults and with the real-scan recipe `--iso-level 0.4` (level chosen on
/// held-out windows of the full slices outside the crop, bench/segment/furan_levels.py), slices
/// 0-2 scored against the hand masks cropped to the same region, next to the author's Otsu
/// masks on the same pixels. About 3 s.
#[test]
fn real_furan_sand_crop_if_present() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/furan-sand-ct");
    let crop = data.join("crop_gray_z0-96_y160-352_x160-352.tif");
    let otsu = data.join("crop_otsu_z0-96_y160-352_x160-352_uint8_96x192x192.raw");
    if !crop.exists() || !otsu.exists() {
        eprintln!("skipping: {} not present", crop.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let score_slice = |lab: &Path, z: usize, raw: bool| {
        let gt = data.join(format!("full_slices/masks_gt_CT00{}.png", z + 1));
        let mut c = bin();
        c.arg("score").arg(lab).arg(&gt).args([
            "--slice",
            &z.to_string(),
            "--gt-crop",
            "160:352,160:352",
            "--json",
        ]);
        if raw {
            c.args(["--shape", "96x192x192", "--dtype", "u8"]);
        }
        let sc = run_json(&mut c);
        assert!(sc["gt_is_mask"].as_bool().unwrap());
        sc["foreground_accuracy"].as_f64().unwrap()
    };
    let run = |name: &str, extra: &[&str]| {
        let lab = dir.path().join(name);
        let s = run_json(
            bin()
                .arg("segment")
                .arg(&crop)
                .arg("--out")
                .arg(&lab)
                .arg("--json")
                .args(extra),
        );
        assert!(s["n_grains"].as_u64().unwrap() > 200, "{s}");
        (0..3)
            .map(|z| score_slice(&lab, z, false))
            .collect::<Vec<_>>()
    };
    let default = run("default.tif", &[]);
    let otsu_run = run("otsu.tif", &["--threshold", "otsu"]);
    let recipe = run("recipe.tif", &["--iso-level", "0.4"]);
    let author: Vec<f64> = (0..3).map(|z| score_slice(&otsu, z, true)).collect();
    eprintln!(
        "default {default:?}\nOtsu {otsu_run:?}\nrecipe {recipe:?}\nauthor's Otsu {author:?}"
    );
    // Measured (2026-12-25): default (surface threshold) 0.9090 / 0.9054 / 0.9090; Otsu
    // 0.9016 / 0.8988 / 0.9089; recipe (--iso-level 0.4 between the surface threshold's
    // phase levels) 0.9144 / 0.9114 / 0.9081; the author's Otsu masks 0.9166 / 0.9105 /
    // 0.9084. The default is at or above Otsu on every slice and beats the author's masks on
    // slice 2; the recipe beats them on slice 1 and stays within 0.0025 elsewhere (no global
    // threshold beats them on all three: crates/segment/README.md, "Real sand").
    for z in 0..3 {
        assert!(
            default[z] >= otsu_run[z],
            "slice {z}: {default:?} vs {otsu_run:?}"
        );
        assert!(
            recipe[z] > author[z] - 0.003,
            "slice {z}: {recipe:?} vs {author:?}"
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&default) > mean(&otsu_run) + 0.004,
        "{default:?} vs {otsu_run:?}"
    );
    assert!(default[2] > author[2], "{default:?} vs {author:?}");
    assert!(
        recipe[0] > default[0] + 0.003 && recipe[1] > default[1] + 0.003,
        "{recipe:?}"
    );
    assert!(recipe[1] > author[1], "{recipe:?} vs {author:?}");
    assert!(mean(&recipe) > 0.911, "{recipe:?}");
}

/// Runs a command that must fail with a clear message: exit status 1 (anyhow's error path), not
/// 101 (a panic). Returns stderr.
fn fails_cleanly(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run grainbreak");
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(
        out.status.code(),
        Some(1),
        "expected a clean failure: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn write_nrrd(path: &Path, ty: &str, sizes_xyz: [usize; 3], payload: &[u8]) {
    let mut b = format!(
        "NRRD0004\ntype: {ty}\ndimension: 3\nsizes: {} {} {}\nencoding: raw\nendian: little\n\n",
        sizes_xyz[0], sizes_xyz[1], sizes_xyz[2]
    )
    .into_bytes();
    b.extend_from_slice(payload);
    std::fs::write(path, b).unwrap();
}

/// The bad-input list of issue 3, each through the CLI: empty volume, a volume with no solid,
/// one giant grain, a constant volume (see `bad_input_gives_clear_errors`), NaN in float data,
/// labels that do not fit u32.
#[test]
fn issue_bad_input_list() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let seg = |input: &Path, out: &str| {
        let mut c = bin();
        c.arg("segment").arg(input).arg("--out").arg(d.join(out));
        c
    };
    // Empty volume: a zero-length NRRD axis, a zero-byte raw file, a raw shape with a zero.
    let e = d.join("empty.nrrd");
    write_nrrd(&e, "uint8", [4, 4, 0], &[]);
    let err = fails_cleanly(&mut seg(&e, "e.tif"));
    assert!(err.contains("zero-size"), "{err}");
    let raw = d.join("empty.raw");
    std::fs::write(&raw, []).unwrap();
    let err = fails_cleanly(seg(&raw, "e.tif").args(["--shape", "2x4x4", "--dtype", "u8"]));
    assert!(
        err.to_lowercase().contains("byte") || err.contains("size"),
        "{err}"
    );
    let err = fails_cleanly(seg(&raw, "e.tif").args(["--shape", "0x4x4", "--dtype", "u8"]));
    assert!(err.contains("zero dimension"), "{err}");
    assert!(!d.join("e.tif").exists());
    // No solid: a manual threshold above every grey value gives an all-pore label volume with
    // a warning, not an error.
    let mut g = vec![100u16; 6 * 16 * 16];
    g[500] = 300;
    let v = d.join("v.tif");
    write_u16(&v, [6, 16, 16], g);
    let s = run_json(seg(&v, "n.tif").args(["--threshold", "1000", "--json"]));
    assert_eq!(s["n_grains"].as_u64().unwrap(), 0, "{s}");
    assert_eq!(s["solid_fraction"].as_f64().unwrap(), 0.0);
    assert!(
        s["warnings"][0].as_str().unwrap().contains("no solid"),
        "{s}"
    );
    let lab = grainbreak_volume::read_volume(&d.join("n.tif"), &Default::default()).unwrap();
    assert!(lab.into_labels().unwrap().data().iter().all(|&l| l == 0));
    // One giant grain: a ball filling most of a 32^3 volume is one grain, whole.
    let n = 32usize;
    let ball = |i: usize| {
        let (z, y, x) = (i / (n * n), (i / n) % n, i % n);
        let r2 = [z, y, x]
            .iter()
            .map(|&c| (c as f64 - 15.5).powi(2))
            .sum::<f64>();
        r2 <= 14.5f64.powi(2)
    };
    let g: Vec<u16> = (0..n * n * n)
        .map(|i| if ball(i) { 3000 } else { 1000 })
        .collect();
    let b = d.join("ball.tif");
    write_u16(&b, [n, n, n], g);
    let s = run_json(seg(&b, "b.tif").arg("--json"));
    assert_eq!(s["n_grains"].as_u64().unwrap(), 1, "{s}");
    let lab = grainbreak_volume::read_volume(&d.join("b.tif"), &Default::default())
        .unwrap()
        .into_labels()
        .unwrap();
    // The ball, up to the median filter's rounding of its surface voxels.
    let n_ball = (0..n * n * n).filter(|&i| ball(i)).count() as f64;
    let n_lab = lab.data().iter().filter(|&&l| l == 1).count() as f64;
    let outside = (0..n * n * n)
        .filter(|&i| lab.data()[i] == 1 && !ball(i))
        .count();
    assert!(
        (n_lab / n_ball - 1.0).abs() < 0.01 && (outside as f64) < 0.01 * n_ball,
        "{n_lab} vs {n_ball}, {outside} outside"
    );
    // NaN in float data: refused with the voxel index.
    let mut f = vec![0.25f32; 4 * 8 * 8];
    f[77] = f32::NAN;
    let fv = d.join("nan.tif");
    write_volume(
        &fv,
        &AnyVolume::F32(Volume::new([4, 8, 8], [1e-5; 3], f).unwrap()),
    )
    .unwrap();
    let err = fails_cleanly(&mut seg(&fv, "f.tif"));
    assert!(err.contains("non-finite") && err.contains("77"), "{err}");
    assert!(!d.join("f.tif").exists());
    // Labels that do not fit u32: 64-bit label files are refused by name, float labels too.
    let l64 = d.join("l64.nrrd");
    let mut p = Vec::new();
    for k in 0..8u64 {
        p.extend_from_slice(&(k << 33).to_le_bytes());
    }
    write_nrrd(&l64, "uint64", [2, 2, 2], &p);
    let err = fails_cleanly(bin().arg("score").arg(&l64).arg(&l64));
    assert!(err.contains("uint64") && err.contains("uint32"), "{err}");
    let lf = d.join("lf.nrrd");
    let p: Vec<u8> = (0..8)
        .flat_map(|k| (k as f32 * 1e10).to_le_bytes())
        .collect();
    write_nrrd(&lf, "float", [2, 2, 2], &p);
    let err = fails_cleanly(bin().arg("score").arg(&lf).arg(&lf));
    assert!(err.contains("labels must be an integer volume"), "{err}");
    // The largest u32 label is still a label: scoring it against itself is exact.
    let top = d.join("top.tif");
    let mut l = vec![0u32; 2 * 4 * 4];
    l[..16].fill(u32::MAX);
    l[16..20].fill(u32::MAX - 1);
    write_labels(&top, &Volume::new([2, 4, 4], [1e-5; 3], l).unwrap()).unwrap();
    let sc = run_json(bin().arg("score").arg(&top).arg(&top).arg("--json"));
    assert_eq!(sc["n_pred"].as_u64().unwrap(), 2, "{sc}");
    assert_eq!(sc["ari"].as_f64().unwrap(), 1.0, "{sc}");
    // --iso-level outside (0, 1), or with a threshold that is not Otsu, is refused.
    let err = fails_cleanly(seg(&b, "x.tif").args(["--iso-level", "1.5"]));
    assert!(err.contains("iso level"), "{err}");
    let err = fails_cleanly(seg(&b, "x.tif").args(["--iso-level", "0.3", "--threshold", "2000"]));
    assert!(err.contains("--iso-level"), "{err}");
}

/// Option values are one enum each (issue 17): an unknown value is refused before anything is
/// read, naming the allowed spellings; the older spellings of the marker rules still work.
#[test]
fn option_values_are_checked_and_spelled_once() {
    for (args, allowed) in [
        (
            vec!["segment", "x.tif", "--out", "y.tif", "--markers", "peak"],
            vec!["h-maxima", "peak-local-max"],
        ),
        (
            vec!["segment", "x.tif", "--out", "y.tif", "--denoise", "wiener"],
            vec!["median", "bilateral"],
        ),
        (
            vec!["fractal", "x.tif", "--mode", "volume"],
            vec!["mass", "boundary", "outline"],
        ),
        (
            vec!["stitch", "x.tif", "--out", "y.tif", "--weight", "dice"],
            vec!["overlap", "iou"],
        ),
        (
            vec!["convert", "x.tif", "y.raw", "--out-endian", "middle"],
            vec!["little", "big"],
        ),
    ] {
        let out = bin().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for a in allowed {
            assert!(err.contains(a), "{args:?}: {err}");
        }
    }
    // The old marker spellings parse (and fail later, on the missing input file).
    for old in ["hmaxima", "peaks", "h-maxima", "peak-local-max"] {
        let out = bin()
            .args([
                "segment",
                "/nonexistent/x.tif",
                "--out",
                "/tmp/y.tif",
                "--markers",
                old,
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "--markers {old}: {err}");
        assert!(err.contains("nonexistent"), "--markers {old}: {err}");
    }
}
