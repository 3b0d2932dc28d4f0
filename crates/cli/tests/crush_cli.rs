//! End-to-end tests of `grainbreak crush`.

use std::path::Path;
use std::process::Command;

mod common;

/// Ellipsoid surface as an OBJ (octahedron subdivided twice, projected), semi-axes in m.
fn write_ellipsoid_obj(path: &Path, r: [f64; 3], open: bool) {
    let mut v: Vec<[f64; 3]> = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let mut t: Vec<[usize; 3]> = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    for _ in 0..3 {
        let mut mid = std::collections::HashMap::new();
        let mut nt = Vec::new();
        let mut m = |a: usize, b: usize, v: &mut Vec<[f64; 3]>| -> usize {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (v[a], v[b]);
                let s = [
                    (p[0] + q[0]) / 2.0,
                    (p[1] + q[1]) / 2.0,
                    (p[2] + q[2]) / 2.0,
                ];
                let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                v.push([s[0] / n, s[1] / n, s[2] / n]);
                v.len() - 1
            })
        };
        for tr in &t {
            let ab = m(tr[0], tr[1], &mut v);
            let bc = m(tr[1], tr[2], &mut v);
            let ca = m(tr[2], tr[0], &mut v);
            nt.extend_from_slice(&[
                [tr[0], ab, ca],
                [ab, tr[1], bc],
                [ca, bc, tr[2]],
                [ab, bc, ca],
            ]);
        }
        t = nt;
    }
    if open {
        t.pop();
    }
    let mut s = String::new();
    for p in &v {
        s.push_str(&format!(
            "v {} {} {}\n",
            p[0] * r[0],
            p[1] * r[1],
            p[2] * r[2]
        ));
    }
    for tr in &t {
        s.push_str(&format!("f {} {} {}\n", tr[0] + 1, tr[1] + 1, tr[2] + 1));
    }
    std::fs::write(path, s).unwrap();
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
}

#[test]
fn crush_small_grain_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("grain.obj");
    // Unit-less coordinates, rescaled to d_eq = 1.2 mm by --scale-to-d.
    write_ellipsoid_obj(&obj, [1.0, 0.85, 0.7], false);
    let cfg = dir.path().join("crush.toml");
    std::fs::write(
        &cfg,
        "platen_velocity_m_s = 0.2\nramp_time_s = 1e-4\nrecord_every = 20\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = bin()
        .args([
            "crush",
            obj.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ])
        .args([
            "--scale-to-d",
            "1.2mm",
            "--blocks",
            "25",
            "--seed",
            "4",
            "--threads",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert_eq!(
        stdout.lines().count(),
        1,
        "--json prints exactly one object"
    );
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let peak = j["peak_force_n"].as_f64().unwrap();
    assert!(peak > 1.0, "peak {peak}");
    let d = j["d_platen_m"].as_f64().unwrap();
    assert!((j["sigma_f_pa"].as_f64().unwrap() - peak / (d * d)).abs() < 1e-6 * peak / (d * d));
    assert!((j["d_eq_m"].as_f64().unwrap() - 1.2e-3).abs() < 0.03 * 1.2e-3);
    assert_eq!(j["params"]["seed"].as_u64(), Some(4));
    assert_eq!(j["params"]["n_blocks"].as_u64(), Some(25));
    for f in [
        "force_displacement.csv",
        "summary.json",
        "bond_breaks.csv",
        "fragments.csv",
        "blocks_before.vtu",
        "blocks_after.vtu",
        "bonds_after.vtp",
        "platens_after.vtp",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Same seed, one thread: identical summary numbers.
    let out2 = dir.path().join("out2");
    let o2 = bin()
        .args([
            "crush",
            obj.to_str().unwrap(),
            "--out",
            out2.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ])
        .args([
            "--scale-to-d",
            "1.2mm",
            "--blocks",
            "25",
            "--seed",
            "4",
            "--threads",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o2.status.success());
    let j2: serde_json::Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert_eq!(j2["peak_force_n"], j["peak_force_n"]);
    assert_eq!(j2["steps"], j["steps"]);
}

#[test]
fn crush_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let open = dir.path().join("open.obj");
    write_ellipsoid_obj(&open, [1e-3, 1e-3, 1e-3], true);
    let o = bin()
        .args([
            "crush",
            open.to_str().unwrap(),
            "--out",
            dir.path().join("o").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr).to_lowercase();
    assert!(err.contains("mesh") && !err.contains("mesh-unit"), "{err}");
    let closed = dir.path().join("ok.obj");
    write_ellipsoid_obj(&closed, [1e-3, 1e-3, 1e-3], false);
    let o = bin()
        .args([
            "crush",
            closed.to_str().unwrap(),
            "--out",
            dir.path().join("o2").to_str().unwrap(),
            "--blocks",
            "5",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("n_blocks"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "bond_modulus_pa = -1.0\n").unwrap();
    let o = bin()
        .args([
            "crush",
            closed.to_str().unwrap(),
            "--out",
            dir.path().join("o3").to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("bond_modulus_pa"));
}

/// `crush LABELS.tif --label N`: a grain of a label volume (the phantom's truth labels, with
/// their voxel size) is meshed by marching cubes and crushed; its volume-equivalent diameter
/// must be that of the labelled voxels, and an absent label or a missing --label are clear
/// errors.
#[test]
fn crush_a_grain_of_a_label_volume() {
    let dir = tempfile::tempdir().unwrap();
    let ph = dir.path().join("ph");
    let o = bin()
        .args(["phantom", "--out"])
        .arg(&ph)
        .args([
            "--shape", "64x96x96", "--grains", "3", "--seed", "2", "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Grain 1 as labelled (phantom grains are cut by the volume's faces, so the truth to
    // compare with is the labelled voxel set: n_voxels x (20 um)^3).
    let csv = std::fs::read_to_string(ph.join("grains.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    let label = row[col("label")].to_string();
    let n_vox: f64 = row[col("n_voxels")].parse().unwrap();
    let d_true = (6.0 * n_vox * 20e-6f64.powi(3) / std::f64::consts::PI).cbrt();
    let cfg = dir.path().join("fast.toml");
    std::fs::write(
        &cfg,
        "platen_velocity_m_s = 0.2\nramp_time_s = 1e-4\nrecord_every = 20\nmax_closure_ratio = 0.2\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = bin()
        .arg("crush")
        .arg(ph.join("labels.tif"))
        .args(["--label", &label, "--out"])
        .arg(&out)
        .arg("--config")
        .arg(&cfg)
        .args(["--blocks", "20", "--seed", "3", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let d = j["d_eq_m"].as_f64().unwrap();
    assert!(
        (d - d_true).abs() < 0.03 * d_true,
        "d_eq {d} m vs {d_true} m of the labelled voxels"
    );
    assert!(j["peak_force_n"].as_f64().unwrap() > 0.0);
    assert!(j["model"]["volume_error_rel"].as_f64().unwrap().abs() < 0.02);
    for f in [
        "summary.json",
        "force_displacement.csv",
        "fragments.csv",
        "fragments_loose.csv",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // A label that is not in the volume.
    let o = bin()
        .arg("crush")
        .arg(ph.join("labels.tif"))
        .args(["--label", "999", "--out"])
        .arg(dir.path().join("o2"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("999"), "{err}");
    // A label volume without --label.
    let o = bin()
        .arg("crush")
        .arg(ph.join("labels.tif"))
        .args(["--out"])
        .arg(dir.path().join("o3"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--label"));
}

/// `grainbreak convergence` on a small box grain: one row per run, the summary per level,
/// the verdict table, and a rerun that resumes every run from the cache (same numbers).
#[test]
fn convergence_runs_summarises_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let stl = dir.path().join("box.stl");
    common::box_stl(&stl, [0.0; 3], [0.7, 0.6, 0.5], false);
    let out = dir.path().join("conv");
    let run = || {
        bin()
            .args([
                "convergence",
                stl.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .args([
                "--blocks",
                "20,30",
                "--seeds",
                "1,2",
                "--sections",
                "face",
                "--quiet",
            ])
            .args(["--scale-to-d", "1.2mm"])
            .output()
            .unwrap()
    };
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("convergence.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4, "{csv}");
    let summary = std::fs::read_to_string(out.join("convergence_summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 1 + 2, "{summary}");
    let md = std::fs::read_to_string(out.join("convergence.md")).unwrap();
    assert!(md.contains("| box | face | 20 | 2 |"), "{md}");
    assert!(md.contains("| box | face | n/a | n/a |"), "{md}");
    // Every mean is the mean of its two runs.
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let mean20: f64 = rows
        .iter()
        .filter(|r| r[2] == "20")
        .map(|r| r[6].parse::<f64>().unwrap())
        .sum::<f64>()
        / 2.0;
    let line20 = summary.lines().nth(1).unwrap();
    let got: f64 = line20.split(',').nth(4).unwrap().parse().unwrap();
    assert!((got - mean20).abs() <= 1e-9 * mean20);
    // The figure: PNG and SVG, and its data table holds the same means (MPa).
    let png = std::fs::read(out.join("convergence_figure.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert!(std::fs::read_to_string(out.join("convergence_figure.svg"))
        .unwrap()
        .contains("<svg"));
    // The runs table is not overwritten by the figure's data.
    assert_eq!(
        std::fs::read_to_string(out.join("convergence.csv")).unwrap(),
        csv
    );
    let figdata = std::fs::read_to_string(out.join("convergence_figure.csv")).unwrap();
    let row20 = figdata.lines().find(|l| l.contains(",20")).unwrap();
    // series ("box, face", quoted), n_cells, mean, sd: the mean is the second field from the end.
    let fig_mean: f64 = row20.rsplit(',').nth(1).unwrap().parse().unwrap();
    assert!(
        (fig_mean - mean20 * 1e-6).abs() <= 1e-6 * mean20 * 1e-6,
        "{row20}"
    );
    // Resume: the cache answers, the tables are byte-identical.
    let t = std::time::Instant::now();
    let o = run();
    assert!(o.status.success());
    assert_eq!(
        std::fs::read_to_string(out.join("convergence.csv")).unwrap(),
        csv
    );
    assert!(t.elapsed().as_secs_f64() < 5.0);
    // Bad input: an unknown section mode is refused before any work.
    let o = bin()
        .args([
            "convergence",
            stl.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--sections", "disc"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("use face, pfc or pfc-area"));
}
