//! Regressions against scipy: numbers printed by bench/weibull/reference_values.py
//! (numpy.polyfit for the closed forms, scipy.optimize.curve_fit with tolerances 1e-14
//! for the nonlinear ones; R^2 and MSE computed there on the original y scale).

use grainbreak_stats::{fit_all, fit_model, Model};

const X: [f64; 12] = [
    1.20, 1.28, 1.35, 1.41, 1.50, 1.57, 1.63, 1.72, 1.80, 1.88, 1.95, 2.00,
];
const Y: [f64; 12] = [
    2.31, 2.40, 2.43, 2.55, 2.61, 2.74, 2.80, 2.95, 3.11, 3.20, 3.41, 3.46,
];

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

#[test]
fn matches_scipy() {
    // (model, a, b, c, r2, mse, tolerance on parameters)
    let cases = [
        (
            Model::Linear,
            0.48003619392323216,
            1.4623932438009963,
            None,
            0.9824342611400263,
            0.002509107216560316,
            1e-10,
        ),
        (
            Model::ExpLoglin,
            1.226848930757551,
            0.5146604238495713,
            None,
            0.9924835888366036,
            0.0010736514782015121,
            1e-10,
        ),
        (
            Model::Exp,
            1.2118931791125487,
            0.5221736841328786,
            None,
            0.9926902714016693,
            0.0010441287396661283,
            1e-6,
        ),
        (
            Model::ExpOffset,
            0.22371713930008702,
            1.0963771499028792,
            Some(1.4753223379529916),
            0.9965153296545901,
            0.000497753700012293,
            1e-4,
        ),
        (
            Model::Power,
            1.909409173839686,
            0.833034063798432,
            None,
            0.979510577933648,
            0.0029267289682291704,
            1e-6,
        ),
    ];
    for (model, a, b, c, r2, mse, tol) in cases {
        let f = fit_model(model, &X, &Y).unwrap();
        assert!(close(f.a, a, tol), "{model}: a = {}", f.a);
        assert!(close(f.b, b, tol), "{model}: b = {}", f.b);
        if let Some(c) = c {
            assert!(close(f.c.unwrap(), c, tol), "{model}: c = {:?}", f.c);
        }
        assert!(close(f.r2.unwrap(), r2, 1e-7), "{model}: r2 = {:?}", f.r2);
        assert!(close(f.mse, mse, 1e-6), "{model}: mse = {}", f.mse);
        assert!(f.converged, "{model}");
        assert!(close(f.predict(1.5), model_eval(model, a, b, c, 1.5), 1e-4));
    }
}

fn model_eval(model: Model, a: f64, b: f64, c: Option<f64>, x: f64) -> f64 {
    match model {
        Model::Linear => a + b * x,
        Model::Exp | Model::ExpLoglin => a * (b * x).exp(),
        Model::ExpOffset => a * (b * x).exp() + c.unwrap(),
        Model::Power => a * x.powf(b),
    }
}

#[test]
fn standard_errors_match_scipy() {
    // sqrt(diag(pcov)) of curve_fit (absolute_sigma=False) at the solution; exp-loglin from
    // numpy.polyfit(cov=True) on ln y, se(a) = a se(ln a). curve_fit differentiates
    // numerically, hence the 1e-6 tolerance even for the linear model.
    let cases: [(Model, &[f64], f64); 5] = [
        (
            Model::Linear,
            &[0.10065653146906564, 0.06183660644085841],
            1e-6,
        ),
        (
            Model::ExpLoglin,
            &[0.028522662364788794, 0.014282448548188352],
            1e-8,
        ),
        (
            Model::Exp,
            &[0.029310016175763367, 0.01427976712764875],
            1e-4,
        ),
        (
            Model::ExpOffset,
            &[
                0.10743897242084345,
                0.18643944043694863,
                0.22798097885102003,
            ],
            1e-3,
        ),
        (
            Model::Power,
            &[0.03893889325568224, 0.03868921608498794],
            1e-4,
        ),
    ];
    for (model, se_ref, tol) in cases {
        let f = fit_model(model, &X, &Y).unwrap();
        let se = f.se.unwrap();
        assert_eq!(se.len(), se_ref.len());
        for (a, b) in se.iter().zip(se_ref) {
            assert!(close(*a, *b, tol), "{model}: se {se:?} vs {se_ref:?}");
        }
    }
}

#[test]
fn exact_models_are_recovered() {
    // Noise-free data of each model: the fit must return the generating parameters and R^2 = 1.
    let x: Vec<f64> = (0..15).map(|i| 0.5 + 0.2 * i as f64).collect();
    let y: Vec<f64> = x.iter().map(|v| 3.0 * (-0.7 * v).exp() + 1.25).collect();
    let f = fit_model(Model::ExpOffset, &x, &y).unwrap();
    assert!(
        close(f.a, 3.0, 1e-6) && close(f.b, -0.7, 1e-6) && close(f.c.unwrap(), 1.25, 1e-6),
        "{f:?}"
    );
    assert!(f.mse < 1e-20);
    let y: Vec<f64> = x.iter().map(|v| 2.0 * v.powf(-1.5)).collect();
    let f = fit_model(Model::Power, &x, &y).unwrap();
    assert!(close(f.a, 2.0, 1e-9) && close(f.b, -1.5, 1e-9));
    // Exponential with y of mixed sign (no log-linear start available).
    let y: Vec<f64> = x.iter().map(|v| -0.5 * (0.9 * v).exp()).collect();
    let f = fit_model(Model::Exp, &x, &y).unwrap();
    assert!(close(f.a, -0.5, 1e-8) && close(f.b, 0.9, 1e-8), "{f:?}");
}

#[test]
fn bad_input_is_reported_per_model() {
    assert!(fit_model(Model::Linear, &[1.0, 2.0], &[1.0, 2.0]).is_err()); // too few for R^2
    assert!(fit_model(Model::Linear, &[1.0, 2.0, 3.0], &[1.0, 2.0]).is_err());
    assert!(fit_model(Model::Linear, &[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_err());
    assert!(fit_model(Model::Linear, &[1.0, f64::NAN, 3.0], &[1.0, 2.0, 3.0]).is_err());
    let x = [-1.0, 1.0, 2.0, 3.0];
    let y = [1.0, -2.0, 3.0, 4.0];
    let all = fit_all(&x, &y);
    assert_eq!(all.len(), 5);
    for (m, r) in &all {
        match m {
            Model::Power | Model::ExpLoglin => assert!(r.is_err(), "{m}"),
            _ => assert!(r.is_ok(), "{m}: {r:?}"),
        }
    }
    // Constant y: R^2 undefined (None), MSE 0.
    let f = fit_model(Model::Linear, &[1.0, 2.0, 3.0], &[5.0, 5.0, 5.0]).unwrap();
    assert!(f.r2.is_none() && f.mse == 0.0);
}

#[test]
fn chow_test_matches_scipy() {
    use grainbreak_stats::compare_two_groups;
    // reference_values.py: curve_fit on each group and pooled, F from the sums of squares,
    // p = scipy.stats.f.sf(F, 2, df_den).
    let x2 = [0.9, 1.0, 1.1, 1.25, 1.3, 1.45, 1.5, 1.6, 1.7, 1.8];
    let y2 = [2.62, 2.60, 2.71, 2.69, 2.80, 2.78, 2.90, 2.86, 2.99, 3.01];
    let c = compare_two_groups(Model::Linear, (&X, &Y), (&x2, &y2)).unwrap();
    assert_eq!((c.df_num, c.df_den), (2, 18));
    assert!(
        close(c.f_statistic, 114.74274702000183, 1e-8),
        "{}",
        c.f_statistic
    );
    assert!(
        close(c.p_value, 5.695145303714669e-11, 1e-5),
        "{}",
        c.p_value
    );
    let c = compare_two_groups(Model::Exp, (&X, &Y), (&x2, &y2)).unwrap();
    assert!(
        close(c.f_statistic, 176.04568969124412, 1e-5),
        "{}",
        c.f_statistic
    );
    assert!(
        close(c.p_value, 1.5229015336667923e-12, 1e-3),
        "{}",
        c.p_value
    );
    // Groups on nearly the same line: no evidence of a difference.
    let x3 = [1.22, 1.33, 1.47, 1.60, 1.75, 1.90];
    let y3 = [
        2.2977999999999996,
        2.3917,
        2.6903,
        2.814,
        3.1175,
        3.2510000000000003,
    ];
    let c = compare_two_groups(Model::Linear, (&X, &Y), (&x3, &y3)).unwrap();
    assert_eq!(c.df_den, 14);
    assert!(
        close(c.f_statistic, 0.3227977605820952, 1e-8),
        "{}",
        c.f_statistic
    );
    assert!(close(c.p_value, 0.7293684944174127, 1e-8), "{}", c.p_value);
    assert!(compare_two_groups(Model::ExpLoglin, (&X, &Y), (&x3, &y3)).is_err());
    assert!(compare_two_groups(Model::Linear, (&X, &Y), (&x3[..2], &y3[..2])).is_err());
}

/// Issue 16 item 5: data whose squares overflow f64 gave "R^2 = NaN, MSE = inf" and infinite
/// standard errors as if they were a fit; every model must now either fit with finite numbers
/// or say why not.
#[test]
fn overflowing_data_is_an_error_never_nan_coefficients() {
    let cases: [(&[f64], &[f64]); 3] = [
        (&[1.0, 2.0, 3.0, 4.0], &[1e300, 1e-300, 1e308, 5.0]),
        (&[1000.0, 2000.0, 3000.0, 4000.0], &[1.0, 2.0, 3.0, 1e300]),
        (&[1e300, 2e300, 3e300, 4e300], &[1.0, 2.0, 3.0, 5.0]),
    ];
    for (x, y) in cases {
        for (m, r) in fit_all(x, y) {
            if let Ok(f) = r {
                let finite = f.a.is_finite()
                    && f.b.is_finite()
                    && f.c.is_none_or(f64::is_finite)
                    && f.r2.is_none_or(f64::is_finite)
                    && f.mse.is_finite()
                    && f.se
                        .as_ref()
                        .is_none_or(|s| s.iter().all(|v| v.is_finite()));
                assert!(finite, "{m:?} on {y:?}: {f:?}");
            }
        }
    }
    // The first case's linear fit is the one that printed NaN: now an error naming overflow.
    let e = fit_model(Model::Linear, cases[0].0, cases[0].1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("overflows"), "{e}");
}

/// Without variation in x no model is identifiable: every model refuses it (power used to
/// report b = 0, R^2 = 0).
#[test]
fn constant_x_is_refused_by_every_model() {
    let (x, y) = ([1.0; 4], [1.0, 2.0, 3.0, 4.0]);
    for (m, r) in fit_all(&x, &y) {
        let e = r
            .expect_err(&format!("{m:?} fitted constant x"))
            .to_string();
        assert!(e.contains("all values are equal"), "{m:?}: {e}");
    }
}
