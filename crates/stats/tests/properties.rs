//! Property tests: optimality of the MLE, invariants of survival estimators, histograms
//! and regressions on random inputs.

use grainbreak_stats::{
    fit_model, histogram, linear_edges, survival_probabilities, weibull_log_likelihood,
    weibull_lr_ci, weibull_mle, Model, SurvivalEstimator,
};
use proptest::prelude::*;

fn sample() -> impl Strategy<Value = Vec<f64>> {
    // Log-uniform over 6 decades so both tiny and huge spreads (small and large m) occur.
    prop::collection::vec(-3.0f64..3.0, 2..60)
        .prop_map(|v| v.into_iter().map(|e| 10f64.powf(e)).collect::<Vec<_>>())
        .prop_filter("not all equal", |v| v.iter().any(|&x| x != v[0]))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn mle_is_a_maximum(x in sample()) {
        let (m, s) = weibull_mle(&x).unwrap();
        prop_assert!(m.is_finite() && m > 0.0 && s.is_finite() && s > 0.0);
        let l = weibull_log_likelihood(&x, m, s);
        for (dm, ds) in [(1.001, 1.0), (0.999, 1.0), (1.0, 1.001), (1.0, 0.999), (1.001, 1.001), (0.999, 0.999)] {
            let lp = weibull_log_likelihood(&x, m * dm, s * ds);
            prop_assert!(l >= lp - 1e-9 * l.abs().max(1.0), "l = {l}, perturbed {lp} at ({dm}, {ds})");
        }
    }

    #[test]
    fn lr_interval_brackets_the_mle(x in sample()) {
        let (m, s) = weibull_mle(&x).unwrap();
        let (mci, sci) = weibull_lr_ci(&x, 0.9).unwrap();
        prop_assert!(mci[0] < m && m < mci[1], "{mci:?} vs {m}");
        prop_assert!(sci[0] < s && s < sci[1], "{sci:?} vs {s}");
        // A wider level gives a wider interval.
        let (mci99, _) = weibull_lr_ci(&x, 0.99).unwrap();
        prop_assert!(mci99[0] < mci[0] && mci99[1] > mci[1]);
    }

    #[test]
    fn survival_is_monotone(x in sample()) {
        for est in SurvivalEstimator::ALL {
            let (sorted, ps) = survival_probabilities(&x, est).unwrap();
            prop_assert!(sorted.windows(2).all(|w| w[0] <= w[1]));
            prop_assert!(ps.windows(2).all(|w| w[0] >= w[1]));
            prop_assert!(ps.iter().all(|&p| p > 0.0 && p <= 1.0));
        }
    }

    #[test]
    fn histogram_conserves_counts(v in prop::collection::vec(-10.0f64..10.0, 0..200), nb in 1usize..20) {
        let h = histogram(&v, &linear_edges(-5.0, 5.0, nb).unwrap()).unwrap();
        prop_assert_eq!(h.counts.iter().sum::<u64>() + h.below + h.above, v.len() as u64);
        prop_assert_eq!(h.below, v.iter().filter(|&&x| x < -5.0).count() as u64);
    }

    #[test]
    fn linear_fit_r2_and_recovery(a in -5.0f64..5.0, b in -5.0f64..5.0,
                                  noise in prop::collection::vec(-0.1f64..0.1, 10)) {
        let x: Vec<f64> = (0..10).map(|i| i as f64 * 0.3).collect();
        let y: Vec<f64> = x.iter().zip(&noise).map(|(xi, e)| a + b * xi + e).collect();
        let f = fit_model(Model::Linear, &x, &y).unwrap();
        if let Some(r2) = f.r2 {
            prop_assert!((0.0..=1.0 + 1e-12).contains(&r2));
        }
        // Least squares is never worse than the generating line.
        let sse_true: f64 = noise.iter().map(|e| e * e).sum();
        prop_assert!(f.sse <= sse_true + 1e-12);
        // And the nonlinear exponential never loses to its own log-linear start on SS_res.
        let yp: Vec<f64> = y.iter().map(|v| v.abs() + 0.5).collect();
        let e = fit_model(Model::Exp, &x, &yp).unwrap();
        let el = fit_model(Model::ExpLoglin, &x, &yp).unwrap();
        prop_assert!(e.sse <= el.sse * (1.0 + 1e-12), "{} > {}", e.sse, el.sse);
    }
}
