//! End-to-end study on a small phantom: tables, figures, report, manifest, resume, and
//! configuration errors.

use std::process::Command;

fn gb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args)
        .output()
        .expect("run grainbreak")
}

/// Two separated box-shaped grains as a label volume (20 um voxels): convex grains with flat
/// faces, whose block models are quick to build and crush.
fn write_ellipsoids(path: &std::path::Path) {
    let (nz, ny, nx) = (40usize, 48usize, 96usize);
    let mut lab = vec![0u32; nz * ny * nx];
    let grains = [
        (1u32, [20.0, 24.0, 24.0], [17.0, 12.0, 10.0]),
        (2, [20.0, 24.0, 70.0], [15.0, 13.0, 11.0]),
    ];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                for (l, c, r) in &grains {
                    let q = ((x as f64 + 0.5 - c[2]) / r[0])
                        .abs()
                        .max(((y as f64 + 0.5 - c[1]) / r[1]).abs())
                        .max(((z as f64 + 0.5 - c[0]) / r[2]).abs());
                    if q <= 1.0 {
                        lab[(z * ny + y) * nx + x] = *l;
                    }
                }
            }
        }
    }
    let v = grainbreak_volume::Volume::new([nz, ny, nx], [20e-6; 3], lab).unwrap();
    grainbreak_volume::write_labels(path, &v).unwrap();
}

fn small_config(dir: &std::path::Path) -> std::path::PathBuf {
    let labels = dir.join("labels.tif");
    write_ellipsoids(&labels);
    let cfg = dir.join("study.toml");
    std::fs::write(
        &cfg,
        format!(
            "[input]\nlabels = \"{}\"\n[segment]\nmethod = \"labels\"\n[select]\nd_min_mm = 0.3\nd_max_mm = 2.0\n[crush]\nn_blocks = 40\nseed = 5\n",
            labels.display()
        ),
    )
    .unwrap();
    cfg
}

#[test]
fn small_study_runs_resumes_and_reports() {
    let d = tempfile::tempdir().unwrap();
    let cfg = small_config(d.path());
    let out = d.path().join("out");
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "particles.csv",
        "fragments.csv",
        "strengths.csv",
        "fits.csv",
        "manifest.json",
        "report.html",
        "summary.json",
        "config.toml",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["n_grains"].as_u64().unwrap(), 2, "{m}");
    let particles = std::fs::read_to_string(out.join("particles.csv")).unwrap();
    assert_eq!(m["n_crushed"].as_u64().unwrap(), 2, "{particles}");
    assert_eq!(m["n_failed"].as_u64().unwrap(), 0, "{m}");
    let strengths = std::fs::read_to_string(out.join("strengths.csv")).unwrap();
    assert_eq!(strengths.lines().count(), 3);
    // The strength diameter is the platen gap: the boxes' short sides, 0.40 and 0.44 mm. A box
    // pressed on a whole face fails in compression, far above the Table 1 bond strengths
    // (29 MPa tension, 28.5 MPa cohesion) but finite.
    for l in strengths.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let d_mm: f64 = f[1].parse::<f64>().unwrap() * 1e3;
        let s: f64 = f[5].parse().unwrap();
        assert!((0.36..0.48).contains(&d_mm), "platen gap {d_mm} mm");
        assert!(s > 29.0 && s < 5000.0, "strength {s} MPa");
    }
    let frags = std::fs::read_to_string(out.join("fragments.csv")).unwrap();
    assert!(
        frags.lines().count() >= 3,
        "each crushed grain has at least one fragment"
    );
    let particles_before = std::fs::read_to_string(out.join("particles.csv")).unwrap();

    // Resume: nothing is redone and the tables are identical.
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--resume",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m2["n_resumed"].as_u64().unwrap(), 2);
    assert_eq!(
        particles_before,
        std::fs::read_to_string(out.join("particles.csv")).unwrap()
    );
}

#[test]
fn config_errors_name_the_field_and_missing_inputs_fail_early() {
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("bad.toml");
    std::fs::write(&cfg, "[strength]\nestimator = \"median\"\n").unwrap();
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        d.path().join("o").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("strength.estimator") && e.contains("bernard"),
        "{e}"
    );

    std::fs::write(&cfg, "[input]\nvolume = \"/nonexistent/scan.tif\"\n").unwrap();
    let out = d.path().join("o2");
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("input.volume"));
    assert!(!out.exists(), "work started before the input was checked");

    let o = gb(&["study", "--print-config"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.contains("[crush]")
            && text.contains("bond_tensile_strength_pa")
            && text.contains("Table 1")
    );
}
