//! End-to-end study on a small phantom: tables, figures, report, manifest, resume, and
//! configuration errors.

use std::process::Command;

mod common;
use common::box_stl;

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

/// FNV-1a, 64 bit: a stable hash that needs no dependency.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Hashes of the small study's tables ([`small_study_runs_resumes_and_reports`]). Last
/// changed 2026-12-25 (second session): default `timestep_safety` 0.8 -> 0.4.
const PINNED_TABLES: [(&str, u64); 4] = [
    ("particles.csv", 0x76b3_a072_243c_ed3a),
    ("strengths.csv", 0xe226_f8f9_0068_4d6e),
    ("fragments.csv", 0x6a4f_4255_8e22_a19d),
    ("fits.csv", 0xb9cc_57e8_fda1_c5f3),
];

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
    // A ParaView time series for grain 1 only.
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str("[paraview]\nlabels = [1]\nevery_steps = 2000\n");
    std::fs::write(&cfg, text).unwrap();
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
    let g1 = out.join("grains/label_00001/crush");
    let pvd = std::fs::read_to_string(g1.join("crush.pvd")).unwrap();
    let n_sets = pvd.lines().filter(|l| l.starts_with("<DataSet")).count();
    assert!(n_sets >= 6 && n_sets % 3 == 0, "{pvd}");
    assert!(g1.join("blocks_after.vtu").is_file());
    assert!(!out.join("grains/label_00002/crush/crush.pvd").exists());
    assert!(out
        .join("grains/label_00002/crush/blocks_after.vtu")
        .is_file());
    // The voxel size in effect and where it came from, in the manifest and the report.
    assert_eq!(m["voxel_size_source"], "file", "{m}");
    assert!((m["voxel_size_m"][0].as_f64().unwrap() - 20e-6).abs() < 1e-12);
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(report.contains("20.0000 x 20.0000 x 20.0000 um, from the input file"));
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
    let summary_before = std::fs::read_to_string(out.join("summary.json")).unwrap();
    // The tables pinned by a hash (issue 17: refactors must not change outputs). A change
    // meant to change results updates the pins and says so in its commit.
    // particles.csv without its wall-time column, the one field that is not a result.
    let pinned_text = |f: &str| {
        let t = std::fs::read_to_string(out.join(f)).unwrap();
        let wall = t
            .lines()
            .next()
            .unwrap()
            .split(',')
            .position(|c| c == "crush_wall_s");
        t.lines()
            .map(|l| {
                let mut c: Vec<&str> = l.split(',').collect();
                if let Some(i) = wall {
                    c.remove(i);
                }
                c.join(",") + "\n"
            })
            .collect::<String>()
    };
    let pins: Vec<(&str, u64)> = [
        "particles.csv",
        "strengths.csv",
        "fragments.csv",
        "fits.csv",
    ]
    .iter()
    .map(|f| (*f, fnv1a(pinned_text(f).as_bytes())))
    .collect();
    println!("{pins:#x?}");
    assert_eq!(pins, PINNED_TABLES);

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
    // Issue 16 item 8: the fits recomputed from cached results are bit-identical (the cache
    // round-trips f64 exactly), so the whole summary is byte for byte the same.
    assert_eq!(
        summary_before,
        std::fs::read_to_string(out.join("summary.json")).unwrap()
    );
}

/// A scan without a voxel size (raw labels) is an error for `study` unless the config gives
/// one; a selection range that keeps no grain is an error naming the measured range and the
/// keys to change.
#[test]
fn study_needs_a_voxel_size_and_says_when_the_selection_is_empty() {
    let d = tempfile::tempdir().unwrap();
    let tif = d.path().join("labels.tif");
    write_ellipsoids(&tif);
    let v = grainbreak_volume::read_volume(&tif, &Default::default()).unwrap();
    let l = v.into_labels().unwrap();
    let raw = d.path().join("labels.raw");
    let bytes: Vec<u8> = l.data().iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(&raw, bytes).unwrap();
    let base = format!(
        "[input]\nlabels = \"{}\"\nraw_shape = \"40x48x96\"\nraw_dtype = \"u32\"\n",
        raw.display()
    );
    let rest = "[segment]\nmethod = \"labels\"\n[select]\nd_min_mm = 5.0\nd_max_mm = 9.0\n[crush]\nn_blocks = 40\n";
    let cfg = d.path().join("a.toml");
    std::fs::write(&cfg, format!("{base}{rest}")).unwrap();
    let out = d.path().join("out_a");
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("carries no voxel size") && err.contains("voxel_size"),
        "{err}"
    );
    assert!(!out.join("labels.tif").exists());
    // With the voxel size in the config the scan is read; the 5-9 mm range keeps nothing, and
    // the message gives the measured range (the boxes are 0.4-0.7 mm) and the keys.
    let cfg = d.path().join("b.toml");
    std::fs::write(&cfg, format!("{base}voxel_size = \"20um\"\n{rest}")).unwrap();
    let out = d.path().join("out_b");
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no grain has d_eq in 5.000-9.000 mm"), "{err}");
    assert!(
        err.contains("the 2 measured grains span d_eq = 0."),
        "{err}"
    );
    assert!(err.contains("select.d_min_mm / select.d_max_mm"), "{err}");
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

#[test]
fn mesh_folder_study_with_lab_data_and_a_rate_sweep() {
    let d = tempfile::tempdir().unwrap();
    let meshes = d.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    // Two closed box grains (mm) and one open mesh, which is reported and skipped.
    box_stl(&meshes.join("g1.stl"), [0.0; 3], [0.34, 0.24, 0.2], false);
    box_stl(
        &meshes.join("g2.stl"),
        [5.0, 0.0, 0.0],
        [0.3, 0.26, 0.22],
        false,
    );
    box_stl(&meshes.join("g3_open.stl"), [0.0; 3], [0.3, 0.3, 0.3], true);
    let curves = d.path().join("lab");
    std::fs::create_dir(&curves).unwrap();
    std::fs::write(
        curves.join("t1.csv"),
        "displacement_mm,force_n\n0,0\n0.01,20\n0.02,40\n0.03,34\n0.04,50\n0.05,80\n0.06,5\n",
    )
    .unwrap();
    std::fs::write(
        curves.join("t2.csv"),
        "displacement_mm,force_n\n0,0\n0.01,30\n0.02,60\n0.03,6\n",
    )
    .unwrap();
    std::fs::write(
        curves.join("t3.csv"),
        "displacement_mm,force_n\n0,0\n0.01,abc\n",
    )
    .unwrap();
    let peaks = d.path().join("lab_sizes.csv");
    std::fs::write(
        &peaks,
        "test_id,d_mm,force_n\nt1,1.0,1\nt2,1.5,1\nt3,1.2,1\n",
    )
    .unwrap();
    let cfg = d.path().join("study.toml");
    std::fs::write(
        &cfg,
        format!(
            "[input]\nmeshes = \"{}\"\nmesh_unit = \"1mm\"\nvoxel_size = \"20um\"\n\
             [select]\nd_min_mm = 0.3\nd_max_mm = 2.0\n\
             [lab]\ncurves = \"{}\"\npeaks = \"{}\"\n\
             [rate_sweep]\nvelocities_m_s = [0.1, 0.4]\n\
             [crush]\nn_blocks = 24\nseed = 3\n",
            meshes.display(),
            curves.display(),
            peaks.display()
        ),
    )
    .unwrap();
    let out = d.path().join("out");
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["n_grains"].as_u64().unwrap(), 2, "{m}");
    assert_eq!(m["n_crushed"].as_u64().unwrap(), 2, "{m}");
    assert!((m["box_count_pitch_m"].as_f64().unwrap() - 20e-6).abs() < 1e-12);
    let issues = m["input_issues"].as_array().unwrap();
    assert_eq!(issues.len(), 1, "{m}");
    assert!(issues[0].as_str().unwrap().contains("g3_open"), "{m}");
    let lab_issues = m["lab_issues"].as_array().unwrap();
    assert_eq!(lab_issues.len(), 1, "{m}");
    assert!(lab_issues[0].as_str().unwrap().contains("t3.csv"), "{m}");

    // Grain volumes from the meshes: 8 h_x h_y h_z.
    let particles = std::fs::read_to_string(out.join("particles.csv")).unwrap();
    let hdr: Vec<&str> = particles.lines().next().unwrap().split(',').collect();
    let vcol = hdr.iter().position(|h| *h == "volume_m3").unwrap();
    let v1: f64 = particles
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(vcol)
        .unwrap()
        .parse()
        .unwrap();
    assert!((v1 - 8.0 * 0.34 * 0.24 * 0.2 * 1e-9).abs() < 1e-15, "{v1}");

    // Lab strengths from the curves' splitting peaks and the sizes table:
    // 80 N / (1 mm)^2 = 80 MPa, 60 N / (1.5 mm)^2 = 26.67 MPa.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let w = s["weibull"].as_array().unwrap();
    let lab = w
        .iter()
        .find(|x| x["source"] == "lab")
        .expect("lab Weibull");
    assert_eq!(lab["n"].as_u64().unwrap(), 2, "{lab}");
    let sim = w.iter().find(|x| x["source"] == "simulation").unwrap();
    assert_eq!(sim["n"].as_u64().unwrap(), 2);

    // The sweep: the smallest grain (g1, 0.131 mm^3 against g2's 0.137 mm^3) crushed at both
    // velocities; Figs. 5 and 6 drawn.
    for v in ["v_0.1000_m_s", "v_0.4000_m_s"] {
        let r: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("rate_sweep").join(v).join("result.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(r["label"].as_u64().unwrap(), 1, "{v}");
        assert!(r["crush"]["peak_force_n"].as_f64().unwrap() > 0.0, "{v}");
    }
    let figs = out.join("figures");
    assert!(figs.join("fig05_loading_rates.png").exists());
    assert!(figs.join("fig06_lab_force_displacement.svg").exists());
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Loading-rate sweep") && html.contains("t3.csv"));
}
