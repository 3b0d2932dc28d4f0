//! End-to-end tests of `grainbreak weibull` and `grainbreak fit`. Expected numbers come
//! from bench/weibull/reference_values.py (scipy / numpy / mpmath, no grainbreak code).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SMALL: [f64; 12] = [
    12.3, 15.1, 17.8, 9.4, 21.0, 14.2, 18.9, 11.7, 16.5, 13.3, 19.6, 10.8,
];
// Exact MLE of SMALL (mpmath root of the profile equation).
const SMALL_M: f64 = 4.74148278033108;
const SMALL_S0: f64 = 16.4684339895146;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("run grainbreak")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn column_csv(header: &str, values: impl IntoIterator<Item = f64>) -> String {
    let mut s = format!("{header}\n");
    for v in values {
        s.push_str(&format!("{v}\n"));
    }
    s
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

fn fails_with(out: &Output, needle: &str) {
    assert!(
        !out.status.success(),
        "should fail: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "stderr {err:?} lacks {needle:?}");
}

#[test]
fn weibull_units_follow_the_column_name() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "mpa.csv", &column_csv("strength_mpa", SMALL));
    let v = json(&run(&["weibull", f.to_str().unwrap(), "--json"]));
    assert!(close(v["m"].as_f64().unwrap(), SMALL_M, 1e-10));
    assert!(close(v["sigma0"].as_f64().unwrap(), SMALL_S0, 1e-10));
    assert_eq!(v["unit"], "MPa");
    assert_eq!(v["method"], "mle");
    assert_eq!(v["n"], 12);
    // Likelihood-ratio interval (scipy profile likelihood): [2.8807, 7.1318], [14.2795, 18.8127].
    assert!(close(
        v["m_ci"][0].as_f64().unwrap(),
        2.8807239669938443,
        1e-6
    ));
    assert!(close(
        v["sigma0_ci"][1].as_f64().unwrap(),
        18.81267454708116,
        1e-6
    ));
    assert_eq!(v["points"]["ps"].as_array().unwrap().len(), 12);

    // Same data in Pa: JSON in Pa, human output in MPa either way.
    let text: String = std::iter::once("id,strength_pa\n".to_string())
        .chain(
            SMALL
                .iter()
                .enumerate()
                .map(|(i, s)| format!("g{i},{}\n", s * 1e6)),
        )
        .collect();
    let f_pa = write(dir.path(), "pa.csv", &text);
    let v = json(&run(&["weibull", f_pa.to_str().unwrap(), "--json"]));
    assert_eq!(v["unit"], "Pa");
    assert!(close(v["sigma0"].as_f64().unwrap(), SMALL_S0 * 1e6, 1e-10));
    for file in [&f, &f_pa] {
        let out = run(&["weibull", file.to_str().unwrap()]);
        assert!(out.status.success());
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("16.4684 MPa"), "{text}");
        assert!(text.contains("m      = 4.7415"), "{text}");
    }
}

#[test]
fn weibull_from_diameter_and_force() {
    // F = sigma * d^2 with d = 1.5 mm: Jaeger strengths are SMALL in MPa again.
    let dir = tempfile::tempdir().unwrap();
    let mut text = "grain,d_mm,force_n\n".to_string();
    for (i, s) in SMALL.iter().enumerate() {
        text.push_str(&format!("{i},1.5,{}\n", s * 1e6 * 1.5e-3 * 1.5e-3));
    }
    let f = write(dir.path(), "df.csv", &text);
    let v = json(&run(&["weibull", f.to_str().unwrap(), "--json"]));
    assert_eq!(v["unit"], "MPa");
    assert!(close(v["sigma0"].as_f64().unwrap(), SMALL_S0, 1e-9));
    assert!(v["input"].as_str().unwrap().contains("Jaeger"));
}

#[test]
fn weibull_lsq_unbiased_and_bootstrap() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "s.csv", &column_csv("strength_mpa", SMALL));
    let p = f.to_str().unwrap();
    // numpy.polyfit on the mean-rank Weibull plot.
    let v = json(&run(&[
        "weibull",
        p,
        "--method",
        "lsq",
        "--ps",
        "mean-rank",
        "--json",
    ]));
    assert!(close(v["m"].as_f64().unwrap(), 3.99628002318901, 1e-10));
    assert!(close(
        v["sigma0"].as_f64().unwrap(),
        16.580624914800318,
        1e-10
    ));
    assert_eq!(v["estimator"], "mean-rank");
    assert_eq!(v["ci_method"], "bootstrap");
    let v2 = json(&run(&[
        "weibull",
        p,
        "--method",
        "lsq",
        "--ps",
        "mean-rank",
        "--json",
    ]));
    assert_eq!(v["m_ci"], v2["m_ci"], "same seed, same interval");
    // Paper estimator drops the P_s = 1 point.
    let v = json(&run(&[
        "weibull", p, "--method", "lsq", "--ps", "paper", "--no-ci", "--json",
    ]));
    assert!(close(v["m"].as_f64().unwrap(), 4.456960784087737, 1e-10));
    assert_eq!(v["n_used"], 11);
    assert!(v["m_ci"].is_null());
    let v = json(&run(&["weibull", p, "--unbiased", "--json"]));
    assert!(close(
        v["m"].as_f64().unwrap(),
        SMALL_M * 10.0 / 11.32,
        1e-10
    ));
}

#[test]
fn weibull_glass_fibre_quality_bar() {
    // The shared data folder sits beside the repository (`../shared`).
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/glass-fibre-strength/smith_naylor_1987_glass_fibre_strength.csv"
    );
    if !Path::new(path).exists() {
        eprintln!("note: {path} not present; glass-fibre CLI test skipped");
        return;
    }
    let v = json(&run(&["weibull", path, "--json"]));
    assert_eq!(format!("{:.3}", v["m"].as_f64().unwrap()), "5.782");
    assert_eq!(format!("{:.3}", v["sigma0"].as_f64().unwrap()), "1.628");
    assert!(v["unit"].is_null(), "the column 'strength' names no unit");
    let out = run(&["weibull", path]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("unit not given"));
}

#[test]
fn weibull_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fails_with(
        &run(&["weibull", d.join("nope.csv").to_str().unwrap()]),
        "nope.csv",
    );
    let f = write(d, "s.csv", &column_csv("strength_mpa", SMALL));
    fails_with(
        &run(&["weibull", f.to_str().unwrap(), "--column", "sigma_mpa"]),
        "no column \"sigma_mpa\"",
    );
    let f = write(d, "t.csv", "strength_mpa\n1.5\n2.x\n3\n");
    fails_with(&run(&["weibull", f.to_str().unwrap()]), "line 3");
    let f = write(d, "one.csv", "strength_mpa\n1.5\n");
    fails_with(&run(&["weibull", f.to_str().unwrap()]), "at least 2");
    let f = write(d, "neg.csv", "strength_mpa\n1.5\n-2\n3\n");
    fails_with(&run(&["weibull", f.to_str().unwrap()]), "must be > 0");
    let f = write(d, "eq.csv", "strength_mpa\n2\n2\n2\n");
    fails_with(
        &run(&["weibull", f.to_str().unwrap()]),
        "all values are equal",
    );
    let f = write(d, "force.csv", "force_n\n1\n2\n");
    fails_with(&run(&["weibull", f.to_str().unwrap()]), "not a strength");
    let f = write(d, "s2.csv", &column_csv("strength_mpa", SMALL));
    fails_with(
        &run(&["weibull", f.to_str().unwrap(), "--ps", "median"]),
        "mean-rank",
    );
    fails_with(
        &run(&["weibull", f.to_str().unwrap(), "--ci", "95"]),
        "between 0 and 1",
    );
    fails_with(
        &run(&[
            "weibull",
            f.to_str().unwrap(),
            "--method",
            "lsq",
            "--unbiased",
        ]),
        "maximum-likelihood",
    );
    let f = write(d, "dneg.csv", "d_mm,force_n\n1.5,10\n-1.5,12\n");
    fails_with(&run(&["weibull", f.to_str().unwrap()]), "diameter");
}

#[test]
fn weibull_from_lab_curves() {
    // 12 curves whose splitting peak is F = sigma * d^2 (sigma from SMALL in MPa, d = 1.5 mm)
    // with an asperity drop of 15 % before it; the Jaeger strengths are SMALL again, so the
    // fit must give the exact MLE of SMALL. Plus a curve without a split and a broken file.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut sizes = "test_id,d_mm\n".to_string();
    let mut curves = vec![];
    let mut long = "test_id,displacement_mm,force_n\n".to_string();
    for (i, s) in SMALL.iter().enumerate() {
        let f = s * 1e6 * 1.5e-3 * 1.5e-3;
        let pts = [
            0.0,
            0.3 * f,
            0.5 * f,
            0.425 * f,
            0.8 * f,
            f,
            0.05 * f,
            0.1 * f,
        ];
        sizes.push_str(&format!("t{i},1.5\n"));
        if i < 6 {
            let mut text = "displacement_mm,force_n\n".to_string();
            for (k, p) in pts.iter().enumerate() {
                text.push_str(&format!("{},{p}\n", k as f64 * 0.01));
            }
            curves.push(write(d, &format!("t{i}.csv"), &text));
        } else {
            for (k, p) in pts.iter().enumerate() {
                long.push_str(&format!("t{i},{},{p}\n", k as f64 * 0.01));
            }
        }
    }
    sizes.push_str("t_stop,1.5\n");
    for k in 0..5 {
        long.push_str(&format!("t_stop,{},{}\n", k as f64 * 0.01, k as f64 * 3.0));
    }
    curves.push(write(d, "long.csv", &long));
    curves.push(write(
        d,
        "broken.csv",
        "displacement_mm,force_n\n0,0\n0.01,x\n",
    ));
    let sizes = write(d, "sizes.csv", &sizes);
    let mut args = vec![
        "weibull".to_string(),
        sizes.display().to_string(),
        "--json".into(),
        "--curves".into(),
    ];
    args.extend(curves.iter().map(|c| c.display().to_string()));
    let out = bin().args(&args).output().unwrap();
    let v = json(&out);
    assert_eq!(v["n"], 12);
    assert!(close(v["m"].as_f64().unwrap(), SMALL_M, 1e-9));
    assert!(close(v["sigma0"].as_f64().unwrap(), SMALL_S0, 1e-9));
    assert_eq!(v["unit"], "MPa");
    let tests = v["lab"]["tests"].as_array().unwrap();
    assert_eq!(tests.len(), 12);
    assert_eq!(tests[0]["peak_index"], 5);
    assert_eq!(v["lab"]["issues"].as_array().unwrap().len(), 2);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("t_stop") && err.contains("no splitting peak"),
        "{err}"
    );
    assert!(
        err.contains("broken.csv") && err.contains("line 3"),
        "{err}"
    );
    // Sizes table without an id column: a clear error.
    let bad = write(d, "nosize.csv", "d_mm\n1.5\n");
    let out = run(&[
        "weibull",
        bad.to_str().unwrap(),
        "--curves",
        curves[0].to_str().unwrap(),
    ]);
    fails_with(&out, "test_id");
}

const X: [f64; 12] = [
    1.20, 1.28, 1.35, 1.41, 1.50, 1.57, 1.63, 1.72, 1.80, 1.88, 1.95, 2.00,
];
const Y: [f64; 12] = [
    2.31, 2.40, 2.43, 2.55, 2.61, 2.74, 2.80, 2.95, 3.11, 3.20, 3.41, 3.46,
];

fn xy_csv() -> String {
    std::iter::once("fd,d_mm\n".to_string())
        .chain(X.iter().zip(Y).map(|(x, y)| format!("{x},{y}\n")))
        .collect()
}

#[test]
fn fit_matches_scipy() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "xy.csv", &xy_csv());
    let v = json(&run(&[
        "fit",
        f.to_str().unwrap(),
        "--x",
        "fd",
        "--y",
        "d_mm",
        "--json",
    ]));
    let fits = v["fits"].as_array().unwrap();
    assert_eq!(fits.len(), 5);
    let get = |name: &str| fits.iter().find(|f| f["model"] == name).unwrap().clone();
    // numpy.polyfit: a = 0.48003619392323216, b = 1.4623932438009963, R^2 = 0.98243426114.
    let lin = get("linear");
    assert!(close(lin["b"].as_f64().unwrap(), 1.4623932438009963, 1e-10));
    assert!(close(
        lin["r2"].as_f64().unwrap(),
        0.9824342611400263,
        1e-10
    ));
    // scipy curve_fit: a = 1.21189318, b = 0.52217368, MSE = 1.04412874e-3; log-linear differs.
    let e = get("exp");
    assert!(close(e["a"].as_f64().unwrap(), 1.2118931791125487, 1e-6));
    assert!(close(
        e["mse"].as_f64().unwrap(),
        0.0010441287396661283,
        1e-6
    ));
    let el = get("exp-loglin");
    assert!(close(el["a"].as_f64().unwrap(), 1.226848930757551, 1e-10));
    assert!(close(
        el["mse"].as_f64().unwrap(),
        0.0010736514782015121,
        1e-8
    ));
    assert!(close(
        get("exp-offset")["r2"].as_f64().unwrap(),
        0.9965153296545901,
        1e-7
    ));
    assert!(close(
        get("power")["b"].as_f64().unwrap(),
        0.833034063798432,
        1e-6
    ));

    let out = run(&[
        "fit",
        f.to_str().unwrap(),
        "--x",
        "fd",
        "--y",
        "d_mm",
        "--model",
        "linear",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("R^2 = 0.982434"), "{text}");
}

#[test]
fn fit_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let f = write(d, "xy.csv", &xy_csv());
    let p = f.to_str().unwrap();
    fails_with(
        &run(&[
            "fit",
            d.join("none.csv").to_str().unwrap(),
            "--x",
            "a",
            "--y",
            "b",
        ]),
        "none.csv",
    );
    fails_with(
        &run(&["fit", p, "--x", "fd", "--y", "nope"]),
        "no column \"nope\"",
    );
    fails_with(
        &run(&["fit", p, "--x", "fd", "--y", "d_mm", "--model", "cubic"]),
        "exp-offset",
    );
    let f = write(d, "bad.csv", "x,y\n1,2\n2,oops\n3,4\n4,5\n");
    fails_with(
        &run(&["fit", f.to_str().unwrap(), "--x", "x", "--y", "y"]),
        "line 3",
    );
    let f = write(d, "two.csv", "x,y\n1,2\n2,3\n");
    fails_with(
        &run(&["fit", f.to_str().unwrap(), "--x", "x", "--y", "y"]),
        "at least 3",
    );
    // Power law needs x > 0: alone it fails, within "all" it is reported and the rest fit.
    let f = write(d, "neg.csv", "x,y\n-1,2\n1,3\n2,5\n3,9\n");
    fails_with(
        &run(&[
            "fit",
            f.to_str().unwrap(),
            "--x",
            "x",
            "--y",
            "y",
            "--model",
            "power",
        ]),
        "> 0",
    );
    let v = json(&run(&[
        "fit",
        f.to_str().unwrap(),
        "--x",
        "x",
        "--y",
        "y",
        "--json",
    ]));
    let fits = v["fits"].as_array().unwrap();
    let power = fits.iter().find(|f| f["model"] == "power").unwrap();
    assert!(power["error"].as_str().unwrap().contains("> 0"));
    assert!(fits.iter().find(|f| f["model"] == "linear").unwrap()["r2"].is_number());
}

#[test]
fn fit_groups_and_f_test() {
    // Two groups; F test numbers from reference_values.py (scipy.stats.f.sf).
    let x2 = [0.9, 1.0, 1.1, 1.25, 1.3, 1.45, 1.5, 1.6, 1.7, 1.8];
    let y2 = [2.62, 2.60, 2.71, 2.69, 2.80, 2.78, 2.90, 2.86, 2.99, 3.01];
    let mut text = "state,fd,d_mm\n".to_string();
    for (x, y) in X.iter().zip(Y) {
        text.push_str(&format!("before,{x},{y}\n"));
    }
    for (x, y) in x2.iter().zip(y2) {
        text.push_str(&format!("after,{x},{y}\n"));
    }
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "g.csv", &text);
    let p = f.to_str().unwrap();
    let v = json(&run(&[
        "fit", p, "--x", "fd", "--y", "d_mm", "--group", "state", "--json",
    ]));
    let groups = v["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 2);
    assert_eq!(groups[0]["group"], "before");
    let lin = groups[0]["fits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["model"] == "linear")
        .unwrap()
        .clone();
    assert!(close(lin["b"].as_f64().unwrap(), 1.4623932438009963, 1e-10));
    assert!(close(
        lin["se"][1].as_f64().unwrap(),
        0.06183660644085841,
        1e-6
    ));
    let cmp = v["comparisons"].as_array().unwrap();
    assert_eq!(cmp.len(), 4, "exp-loglin is not compared");
    let c = cmp.iter().find(|c| c["model"] == "linear").unwrap();
    assert!(close(
        c["f_statistic"].as_f64().unwrap(),
        114.74274702000183,
        1e-8
    ));
    assert_eq!(c["df_den"], 18);
    let out = run(&["fit", p, "--x", "fd", "--y", "d_mm", "--group", "state"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("F(2, 18) = 114.7427"), "{text}");
    fails_with(
        &run(&["fit", p, "--x", "fd", "--y", "d_mm", "--group", "phase"]),
        "no column \"phase\"",
    );
    let small = write(
        dir.path(),
        "s.csv",
        "g,x,y\na,1,2\na,2,3\na,3,5\nb,1,1\nb,2,2\n",
    );
    fails_with(
        &run(&[
            "fit",
            small.to_str().unwrap(),
            "--x",
            "x",
            "--y",
            "y",
            "--group",
            "g",
        ]),
        "group \"b\"",
    );
}
