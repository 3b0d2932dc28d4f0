//! Weibull fits against independently computed values (scipy / numpy; see
//! bench/weibull/reference_values.py, which prints every number used here).

use grainbreak_stats::{
    mle_unbiasing_factor, weibull_fit, weibull_lr_ci, weibull_lsq, weibull_mle, CiMethod,
    SurvivalEstimator, WeibullMethod, WeibullOptions,
};

/// 12 made-up strengths (MPa), no ties.
const SMALL: [f64; 12] = [
    12.3, 15.1, 17.8, 9.4, 21.0, 14.2, 18.9, 11.7, 16.5, 13.3, 19.6, 10.8,
];

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

#[test]
fn small_mle_matches_scipy() {
    // Root of the profile equation in 40-digit arithmetic (mpmath, reference_values.py).
    let (m, s) = weibull_mle(&SMALL).unwrap();
    assert!(close(m, 4.74148278033108, 1e-12), "m = {m}");
    assert!(close(s, 16.4684339895146, 1e-12), "sigma0 = {s}");
    // scipy.stats.weibull_min.fit(SMALL, floc=0) = (4.741484007106624, 16.468413015163435):
    // its optimiser stops ~3e-7 short of the root.
    assert!(close(m, 4.741484007106624, 1e-6) && close(s, 16.468413015163435, 1e-5));
    // The MLE is scale-equivariant: the same data in Pa gives the same m, sigma0 * 1e6.
    let pa: Vec<f64> = SMALL.iter().map(|v| v * 1e6).collect();
    let (m2, s2) = weibull_mle(&pa).unwrap();
    assert!(close(m2, m, 1e-10) && close(s2, s * 1e6, 1e-10));
}

#[test]
fn small_lr_interval_matches_numerical_profile() {
    // Profile likelihood maximised with scipy.optimize.minimize_scalar, crossings by brentq.
    let (mci, sci) = weibull_lr_ci(&SMALL, 0.95).unwrap();
    assert!(close(mci[0], 2.8807239669938443, 1e-6), "{mci:?}");
    assert!(close(mci[1], 7.13184162869535, 1e-6), "{mci:?}");
    assert!(close(sci[0], 14.279548207284323, 1e-6), "{sci:?}");
    assert!(close(sci[1], 18.81267454708116, 1e-6), "{sci:?}");
}

#[test]
fn small_lsq_matches_numpy_polyfit() {
    let cases = [
        (
            SurvivalEstimator::Paper,
            4.456960784087737,
            17.021548373981357,
            11,
        ),
        (
            SurvivalEstimator::MeanRank,
            3.99628002318901,
            16.580624914800318,
            12,
        ),
        (
            SurvivalEstimator::Hazen,
            4.732076567499215,
            16.435017748367475,
            12,
        ),
        (
            SurvivalEstimator::Bernard,
            4.38602013166457,
            16.49412051866192,
            12,
        ),
    ];
    for (est, m_ref, s_ref, used) in cases {
        let (m, s, r2, n_used) = weibull_lsq(&SMALL, est).unwrap();
        assert!(close(m, m_ref, 1e-10), "{est}: m = {m}");
        assert!(close(s, s_ref, 1e-10), "{est}: sigma0 = {s}");
        assert_eq!(n_used, used);
        assert!(r2 > 0.9 && r2 <= 1.0);
    }
}

#[test]
fn fit_struct_json_keys() {
    let f = weibull_fit(&SMALL, &WeibullOptions::default()).unwrap();
    let v = serde_json::to_value(&f).unwrap();
    for key in [
        "m",
        "sigma0",
        "method",
        "n",
        "m_ci",
        "sigma0_ci",
        "estimator",
        "confidence",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["method"], "mle");
    assert_eq!(v["n"], 12);
    assert_eq!(v["ci_method"], "likelihood-ratio");
    let ci = f.m_ci.unwrap();
    assert!(ci[0] < f.m && f.m < ci[1]);
}

#[test]
fn unbiasing() {
    // Ross (1996): (N - 2) / (N - 0.68); ASTM C1239 tabulates 0.955 at N = 30.
    assert!((mle_unbiasing_factor(30).unwrap() - 0.955).abs() < 5e-4);
    assert!(mle_unbiasing_factor(2).is_err());
    let opts = WeibullOptions {
        unbiased: true,
        ..Default::default()
    };
    let f = weibull_fit(&SMALL, &opts).unwrap();
    assert!(close(f.m, 4.74148278033108 * 10.0 / 11.32, 1e-12));
    assert!(close(f.m_raw, 4.74148278033108, 1e-12));
    let bad = WeibullOptions {
        unbiased: true,
        method: WeibullMethod::Lsq,
        ..Default::default()
    };
    assert!(weibull_fit(&SMALL, &bad).is_err());
}

#[test]
fn unbiasing_factor_removes_the_mean_bias() {
    // m_hat / m is pivotal, so simulate Weibull(m = 1, sigma0 = 1) samples of N = 30 by
    // inversion and check that the factor brings the mean estimate to within 1.5 % of 1
    // (standard error of the mean of 4000 estimates ~ 0.23 %).
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let n = 30;
    let reps = 4000;
    let mut sum = 0.0;
    for _ in 0..reps {
        let x: Vec<f64> = (0..n).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
        sum += weibull_mle(&x).unwrap().0;
    }
    let mean_raw = sum / reps as f64;
    // Expected raw bias at N = 30: +4.7 % (analysis.md).
    assert!(mean_raw > 1.03 && mean_raw < 1.065, "raw mean {mean_raw}");
    let mean_unbiased = mean_raw * mle_unbiasing_factor(n).unwrap();
    assert!(
        (mean_unbiased - 1.0).abs() < 0.015,
        "unbiased mean {mean_unbiased}"
    );
}

#[test]
fn bootstrap_is_deterministic_and_brackets() {
    let opts = WeibullOptions {
        ci_method: CiMethod::Bootstrap,
        bootstrap_replicates: 500,
        seed: 42,
        ..Default::default()
    };
    let a = weibull_fit(&SMALL, &opts).unwrap();
    let b = weibull_fit(&SMALL, &opts).unwrap();
    assert_eq!(a, b);
    let c = weibull_fit(
        &SMALL,
        &WeibullOptions {
            seed: 43,
            ..opts.clone()
        },
    )
    .unwrap();
    assert_ne!(a.m_ci, c.m_ci);
    let ci = a.m_ci.unwrap();
    assert!(ci[0] < a.m && a.m < ci[1], "{ci:?}");
    let sci = a.sigma0_ci.unwrap();
    assert!(sci[0] < a.sigma0 && a.sigma0 < sci[1]);
    // Bootstrap intervals for the least-squares fit too.
    let l = weibull_fit(
        &SMALL,
        &WeibullOptions {
            method: WeibullMethod::Lsq,
            ..opts
        },
    )
    .unwrap();
    assert!(l.m_ci.unwrap()[0] < l.m && l.m < l.m_ci.unwrap()[1]);
    // The likelihood interval is not defined for least squares.
    let lr_lsq = WeibullOptions {
        method: WeibullMethod::Lsq,
        ..Default::default()
    };
    assert!(weibull_fit(&SMALL, &lr_lsq).is_err());
}

#[test]
fn bad_input() {
    assert!(weibull_mle(&[]).is_err());
    assert!(weibull_mle(&[1.0]).is_err());
    assert!(weibull_mle(&[2.0, 2.0, 2.0]).is_err());
    assert!(weibull_mle(&[1.0, -2.0, 3.0]).is_err());
    assert!(weibull_mle(&[1.0, f64::NAN, 3.0]).is_err());
    assert!(weibull_mle(&[1.0, 0.0, 3.0]).is_err());
    // Two distinct values: the MLE exists.
    assert!(weibull_mle(&[1.0, 2.0]).is_ok());
    // Paper estimator on 2 values leaves 1 point: no line.
    assert!(weibull_lsq(&[1.0, 2.0], SurvivalEstimator::Paper).is_err());
    assert!(weibull_lr_ci(&SMALL, 1.5).is_err());
}

/// The shared data folder sits beside the repository (`../shared`).
const GLASS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/glass-fibre-strength/smith_naylor_1987_glass_fibre_strength.csv"
);

fn glass() -> Option<Vec<f64>> {
    let path = std::path::Path::new(GLASS);
    if !path.exists() {
        eprintln!("note: {GLASS} not present; glass-fibre reference test skipped");
        return None;
    }
    let t = grainbreak_stats::Table::read(path).unwrap();
    Some(t.numeric_column("strength").unwrap())
}

#[test]
fn glass_fibre_mle_quality_bar() {
    let Some(x) = glass() else { return };
    assert_eq!(x.len(), 63);
    let (m, s) = weibull_mle(&x).unwrap();
    // Issue 7 quality bar: m = 5.782, sigma0 = 1.628 to 3 decimals; scipy gives
    // m = 5.7819540136757155, sigma0 = 1.6282783615267755 (reference_fits_scipy.json, to
    // scipy's optimiser tolerance); the exact root (mpmath) is 5.781971625345331, 1.6282769040265415.
    assert_eq!(format!("{m:.3} {s:.3}"), "5.782 1.628");
    assert!(close(m, 5.781971625345331, 1e-12) && close(s, 1.6282769040265415, 1e-12));
    assert!(close(m, 5.7819540136757155, 1e-5) && close(s, 1.6282783615267755, 1e-5));
    let (mci, sci) = weibull_lr_ci(&x, 0.95).unwrap();
    assert!(close(mci[0], 4.703145805162358, 1e-6) && close(mci[1], 6.957748570441629, 1e-6));
    assert!(close(sci[0], 1.554892313384844, 1e-6) && close(sci[1], 1.702806008190279, 1e-6));
}

#[test]
fn glass_fibre_lsq_matches_readme() {
    let Some(x) = glass() else { return };
    // reference_fits_scipy.json ("lsq_y_on_x ..."), README: 4.41, 4.73, 4.58, 5.02.
    let cases = [
        (
            SurvivalEstimator::MeanRank,
            4.407166638482002,
            1.6596885439595208,
        ),
        (
            SurvivalEstimator::Hazen,
            4.733539893125531,
            1.652228056584439,
        ),
        (
            SurvivalEstimator::Bernard,
            4.584775241254697,
            1.6555155260790042,
        ),
        (
            SurvivalEstimator::PaperRank,
            5.021924041674337,
            1.6603097001638192,
        ),
        // Eq. 3 as written, ties sharing one P_s (numpy, reference_values.py): differs
        // from the rank version because the 63 strengths contain 12 repeated values.
        (
            SurvivalEstimator::Paper,
            4.996827345970755,
            1.6662332393203942,
        ),
    ];
    for (est, m_ref, s_ref) in cases {
        let (m, s, _, _) = weibull_lsq(&x, est).unwrap();
        assert!(close(m, m_ref, 1e-10), "{est}: m = {m}");
        assert!(close(s, s_ref, 1e-10), "{est}: sigma0 = {s}");
    }
}

#[test]
fn lr_interval_of_two_widely_spread_values() {
    // Found by proptest: the sigma0 profile of two values 4 decades apart falls off only like
    // -n ln ln sigma0, so the interval end is far away; it must still be found (or reported
    // open), never an error. m has a finite interval around the MLE.
    let x = [0.004441152705098711, 76.3591631500073];
    let (m, s) = weibull_mle(&x).unwrap();
    let (mci, sci) = weibull_lr_ci(&x, 0.95).unwrap();
    assert!(
        mci[0] < m && m < mci[1] && mci[1].is_finite(),
        "{mci:?} {m}"
    );
    assert!(sci[0] < s && s < sci[1], "{sci:?} {s}");
}

#[test]
fn size_effect_matches_numpy_and_recovers_an_exact_power_law() {
    use grainbreak_stats::size_effect;
    // numpy.polyfit(ln D, ln SMALL, 1) (reference_values.py); prediction -3 / m_MLE.
    let d = [
        1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 1.25, 1.55, 1.85,
    ];
    let s = size_effect(&d, &SMALL).unwrap();
    assert!(
        close(s.exponent, 0.10066360754754768, 1e-10),
        "{}",
        s.exponent
    );
    assert!(close(s.prefactor, 13.972018880779212, 1e-10));
    assert!(close(s.predicted_exponent, -0.6327134651727072, 1e-10));
    // Strengths exactly proportional to d^(-3/5): the fitted exponent is -0.6.
    let exact: Vec<f64> = d.iter().map(|v| 20.0 * v.powf(-0.6)).collect();
    let s = size_effect(&d, &exact).unwrap();
    assert!((s.exponent + 0.6).abs() < 1e-12 && close(s.prefactor, 20.0, 1e-12));
    assert!(size_effect(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_err());
    assert!(size_effect(&[1.0, 2.0], &[1.0, 2.0, 3.0]).is_err());
}
