//! `grainbreak calibrate`: the bond strengths are scaled until the simulated Weibull sigma_0
//! matches a target; rounds are cached so a rerun crushes nothing twice.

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

#[test]
fn calibration_reaches_the_target_and_reuses_finished_rounds() {
    let d = tempfile::tempdir().unwrap();
    let g = d.path().join("grains");
    std::fs::create_dir(&g).unwrap();
    // Point-loaded grains: their strength comes from bond failure (a box pressed on a whole
    // face fails by crushing at the closure limit, whatever the bond strengths).
    octahedron_stl(&g.join("a.stl"), [0.5, 0.4, 0.3]);
    octahedron_stl(&g.join("b.stl"), [0.45, 0.42, 0.32]);
    octahedron_stl(&g.join("c.stl"), [0.55, 0.38, 0.3]);
    let out = d.path().join("cal");
    let base = [
        "calibrate",
        "--grains",
        g.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--blocks",
        "16",
        "--quiet",
    ];
    // One round at the Table 1 strengths against an unreachable 1 kPa: not converged, a
    // non-zero exit, and the round's sigma_0 on record.
    let mut a = base.to_vec();
    a.extend(["--target-sigma0", "1kPa", "--max-rounds", "1"]);
    let o = gb(&a);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("did not reach"));
    let c = json(&out.join("calibration.json"));
    let s1 = c["rounds"][0]["sigma0_pa"].as_f64().unwrap();
    assert_eq!(c["rounds"][0]["factor"].as_f64().unwrap(), 1.0);
    assert!(s1 > 1e6 && s1 < 5e9, "{s1}");

    // Target 70 % of it: the strengths scale roughly in proportion to the bond strengths
    // (measured: a factor of 0.85 with 16 blocks), reached in a few rounds; the factor-1
    // round is reused from the cache.
    let target = format!("{}", 0.7 * s1);
    let mut a = base.to_vec();
    a.extend(["--target-sigma0", &target, "--tolerance", "0.03", "--json"]);
    let o = gb(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(c["converged"], true, "{c}");
    let achieved = c["achieved_sigma0_pa"].as_f64().unwrap();
    assert!((achieved / (0.7 * s1) - 1.0).abs() < 0.03, "{c}");
    let k = c["factor"].as_f64().unwrap();
    assert!(k > 0.5 && k < 0.95, "{c}");
    assert!(c["rounds"].as_array().unwrap().len() <= 6, "{c}");
    assert_eq!(c["rounds"][0]["sigma0_pa"].as_f64().unwrap(), s1);
    let t = c["bond_tensile_strength_pa"].as_f64().unwrap();
    assert!((t - 29e6 * k).abs() < 1.0, "{c}");
    let toml = std::fs::read_to_string(out.join("crush_calibrated.toml")).unwrap();
    assert!(toml.contains("bond_tensile_strength_pa"), "{toml}");

    // A rerun reads every grain back from the cache: same answer.
    let o2 = gb(&a);
    assert!(o2.status.success());
    let c2: serde_json::Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert_eq!(c, c2);

    // Bad input: one grain cannot give a Weibull fit; an unknown unit is named.
    let one = d.path().join("one");
    std::fs::create_dir(&one).unwrap();
    octahedron_stl(&one.join("a.stl"), [0.5, 0.4, 0.3]);
    let o = gb(&[
        "calibrate",
        "--grains",
        one.to_str().unwrap(),
        "--target-sigma0",
        "50MPa",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("at least 2"));
    let o = gb(&[
        "calibrate",
        "--grains",
        g.to_str().unwrap(),
        "--target-sigma0",
        "50psi",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("psi"));
}
