//! A study that maps a mesh folder onto a size range, calibrates the bond strengths on the
//! odd size ranks and validates on the even ones, with the paper comparison in the report.

use std::process::Command;

mod common;
use common::octahedron_stl;

fn gb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args)
        .output()
        .expect("run grainbreak")
}

fn json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn weibull<'a>(s: &'a serde_json::Value, source: &str) -> &'a serde_json::Value {
    s["weibull"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["source"] == source)
        .unwrap_or_else(|| panic!("no {source} Weibull in {s}"))
}

/// Runs a study of the mesh folder `meshes` with 16 blocks; `extra` (TOML) follows the
/// `[input]` lines.
fn study(dir: &std::path::Path, meshes: &std::path::Path, extra: &str) -> std::path::PathBuf {
    let cfg = dir.join("study.toml");
    std::fs::write(
        &cfg,
        format!(
            "[input]\nmeshes = \"{}\"\nmesh_unit = \"1mm\"\n{extra}\n\
             [select]\nd_min_mm = 0.1\nd_max_mm = 5.0\n\
             [crush]\nn_blocks = 16\nseed = 2\n",
            meshes.display()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let o = gb(&[
        "study",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The size range (an `[input]` line) and a `[calibrate]` section.
fn range_and_calibrate(calibrate: &str) -> String {
    format!("mesh_scale_to_range = [\"1.2mm\", \"1.8mm\"]\n[calibrate]\n{calibrate}")
}

#[test]
fn size_range_calibration_halves_and_paper_table() {
    let d = tempfile::tempdir().unwrap();
    let meshes = d.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    // Six point-loaded grains (their strength comes from bond failure) whose sizes are out of
    // file order: size ranks by volume r_x r_y r_z are g4 < g2 < g6 < g1 < g5 < g3.
    let radii = [
        [0.50, 0.40, 0.30],
        [0.45, 0.38, 0.30],
        [0.60, 0.45, 0.36],
        [0.40, 0.35, 0.28],
        [0.55, 0.42, 0.34],
        [0.48, 0.40, 0.31],
    ];
    for (i, r) in radii.iter().enumerate() {
        octahedron_stl(&meshes.join(format!("g{}.stl", i + 1)), *r);
    }

    // One round against an unreachable target: the study goes on with factor 1, says it did
    // not converge, and the calibration half's strengths are the round's strengths exactly.
    let out = study(
        d.path(),
        &meshes,
        &range_and_calibrate("target_sigma0 = \"1kPa\"\nmax_rounds = 1"),
    );
    let c = json(&out.join("calibration").join("calibration.json"));
    assert_eq!(c["converged"], false, "{c}");
    assert_eq!(c["factor"].as_f64().unwrap(), 1.0);
    let s = json(&out.join("summary.json"));
    let cal = &s["calibration"];
    let labels = |v: &serde_json::Value| -> Vec<u64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect()
    };
    assert_eq!(labels(&cal["calibration_labels"]), vec![4, 6, 5], "{cal}");
    assert_eq!(labels(&cal["validation_labels"]), vec![2, 1, 3], "{cal}");
    let round: Vec<f64> = c["rounds"][0]["strengths_pa"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let half = weibull(&s, "calibration half")["sigma0_pa"]
        .as_f64()
        .unwrap();
    let round1 = c["rounds"][0]["sigma0_pa"].as_f64().unwrap();
    assert_eq!(half, round1, "study and calibration disagree: {s}");
    assert_eq!(round.len(), 3);
    assert_eq!(weibull(&s, "validation half")["n"].as_u64().unwrap(), 3);
    assert_eq!(weibull(&s, "simulation")["n"].as_u64().unwrap(), 6);

    // The sizes: smallest grain at 1.2 mm, largest at 1.8 mm (d_eq of the measured mesh).
    let p = std::fs::read_to_string(out.join("particles.csv")).unwrap();
    let hdr: Vec<&str> = p.lines().next().unwrap().split(',').collect();
    let col = hdr.iter().position(|h| *h == "d_eq_m").unwrap();
    let ds: Vec<f64> = p
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    let lo = ds.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = ds.iter().copied().fold(0.0, f64::max);
    assert!(
        (lo - 1.2e-3).abs() < 1e-9 && (hi - 1.8e-3).abs() < 1e-9,
        "{ds:?}"
    );

    // The paper comparison is in summary.json and the report.
    let rows = s["paper_comparison"].as_array().unwrap();
    let sigma = rows
        .iter()
        .find(|r| r["quantity"].as_str().unwrap().contains("validation half"))
        .expect("validation sigma_0 row");
    assert_eq!(sigma["agrees"], false, "{sigma}");
    assert!(rows.iter().any(|r| r["quantity"] == "calibration"));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("The paper vs this study") && html.contains("not converged"));

    // A reachable target (70 % of the factor-1 sigma_0): converged, the calibration half of
    // the study at the achieved sigma_0, the first round read back from the cache.
    let s1 = c["rounds"][0]["sigma0_pa"].as_f64().unwrap();
    let out = study(
        d.path(),
        &meshes,
        &range_and_calibrate(&format!(
            "target_sigma0 = \"{}\"\ntolerance = 0.05",
            0.7 * s1
        )),
    );
    let c = json(&out.join("calibration").join("calibration.json"));
    assert_eq!(c["converged"], true, "{c}");
    assert_eq!(c["rounds"][0]["sigma0_pa"].as_f64().unwrap(), s1);
    let k = c["factor"].as_f64().unwrap();
    assert!(k > 0.4 && k < 0.95, "{c}");
    let s = json(&out.join("summary.json"));
    let achieved = c["achieved_sigma0_pa"].as_f64().unwrap();
    // Same strengths, summed in another order by the fit: equal to rounding.
    let half = weibull(&s, "calibration half")["sigma0_pa"]
        .as_f64()
        .unwrap();
    assert!(
        (half / achieved - 1.0).abs() < 1e-12,
        "{half} vs {achieved}"
    );
    // Grain by grain the study's strengths are the kept round's (strengths.csv keeps 10
    // significant digits).
    let kept = c["rounds"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["factor"] == c["factor"])
        .unwrap();
    let mut a: Vec<f64> = kept["strengths_pa"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let mut b = grain_strengths(&out, &[4, 6, 5]);
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!((x / y - 1.0).abs() < 1e-9, "{a:?} vs {b:?}");
    }
    assert!((achieved / (0.7 * s1) - 1.0).abs() < 0.05);
    let toml =
        std::fs::read_to_string(out.join("calibration").join("crush_calibrated.toml")).unwrap();
    assert!(!toml.contains("NOT converged") && toml.contains("bond_tensile_strength_pa"));
}

/// sigma_f of the given labels from the study's strengths.csv.
fn grain_strengths(out: &std::path::Path, labels: &[u64]) -> Vec<f64> {
    let t = std::fs::read_to_string(out.join("strengths.csv")).unwrap();
    let hdr: Vec<&str> = t.lines().next().unwrap().split(',').collect();
    let lc = hdr.iter().position(|h| *h == "label").unwrap();
    let sc = hdr.iter().position(|h| *h == "strength_pa").unwrap();
    t.lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| labels.contains(&f[lc].parse().unwrap()))
        .map(|f| f[sc].parse().unwrap())
        .collect()
}

#[test]
fn calibration_and_range_settings_are_checked() {
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("s.toml");
    for (text, key) in [
        ("[calibrate]\ngrains = \"half\"\n", "calibrate.grains"),
        ("[calibrate]\ntarget_sigma0 = \"-5MPa\"\n", "calibrate"),
        (
            "[calibrate]\ntarget_sigma0 = \"51MPa\"\ntolerance = 0.9\n",
            "calibrate",
        ),
        (
            "[input]\nmesh_scale_to_range = [\"1.8mm\", \"1.2mm\"]\n",
            "input.mesh_scale_to_range",
        ),
        (
            "[input]\nmesh_scale_to_d = \"1mm\"\nmesh_scale_to_range = [\"1.2mm\", \"1.8mm\"]\n",
            "input.mesh_scale_to_range",
        ),
    ] {
        std::fs::write(&cfg, text).unwrap();
        let o = gb(&[
            "study",
            cfg.to_str().unwrap(),
            "--out",
            d.path().join("o").to_str().unwrap(),
            "--quiet",
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{text} accepted");
        assert!(err.contains(key), "{text}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn d_eq_strength_diameter_is_used() {
    // strength.diameter = "d-eq" puts the volume-equivalent diameter in sigma_f = F / d^2
    // (it was silently the platen gap before).
    let d = tempfile::tempdir().unwrap();
    let meshes = d.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    octahedron_stl(&meshes.join("a.stl"), [0.5, 0.4, 0.3]);
    octahedron_stl(&meshes.join("b.stl"), [0.45, 0.42, 0.32]);
    let out = study(d.path(), &meshes, "[strength]\ndiameter = \"d-eq\"");
    let t = std::fs::read_to_string(out.join("strengths.csv")).unwrap();
    let hdr: Vec<&str> = t.lines().next().unwrap().split(',').collect();
    let at = |n: &str| hdr.iter().position(|h| *h == n).unwrap();
    let mut n = 0;
    for l in t.lines().skip(1) {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let (dm, deq, force, s) = (
            f[at("d_m")],
            f[at("d_eq_m")],
            f[at("force_n")],
            f[at("strength_pa")],
        );
        // The block model's d_eq (the crusher's) and the mesh's agree to the cut's accuracy.
        assert!((dm / deq - 1.0).abs() < 0.02, "{l}");
        assert!((s / (force / (dm * dm)) - 1.0).abs() < 1e-8, "{l}");
        n += 1;
    }
    assert_eq!(n, 2);
}
