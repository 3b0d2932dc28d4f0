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
