//! The analysis of a study's crush results: strengths, survival, Weibull, and the fits of
//! the fractal dimension against size, strength and shape.

use crate::config::StudyConfig;
use crate::results::{FitRecord, GrainRecord, Morphology, StudyResults, WeibullSummary};

fn fit(
    relation: &str,
    xname: &str,
    yname: &str,
    x: &[f64],
    y: &[f64],
    models: &[grainbreak_stats::Model],
) -> Vec<FitRecord> {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .collect();
    if pts.len() < 3 {
        return vec![];
    }
    let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
    models
        .iter()
        .filter_map(|&m| grainbreak_stats::fit_model(m, &xs, &ys).ok())
        .map(|r| FitRecord {
            relation: relation.into(),
            x: xname.into(),
            y: yname.into(),
            model: r.model.name().into(),
            params: std::iter::once(r.a)
                .chain(std::iter::once(r.b))
                .chain(r.c)
                .collect(),
            r2: r.r2.unwrap_or(f64::NAN),
            mse: r.mse,
            n: r.n,
        })
        .collect()
}

/// Strength statistics and the paper's regressions.
pub fn analyse(r: &mut StudyResults, cfg: &StudyConfig) {
    use grainbreak_stats::{Model, SurvivalEstimator, WeibullMethod, WeibullOptions};
    let strengths: Vec<f64> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref())
        .map(|c| c.sigma_f_pa)
        .filter(|s| s.is_finite() && *s > 0.0)
        .collect();
    let est = match cfg.strength.estimator.as_str() {
        "mean-rank" => SurvivalEstimator::MeanRank,
        "hazen" => SurvivalEstimator::Hazen,
        "bernard" => SurvivalEstimator::Bernard,
        _ => SurvivalEstimator::Paper,
    };
    let opts = WeibullOptions {
        method: if cfg.strength.weibull_method == "lsq" {
            WeibullMethod::Lsq
        } else {
            WeibullMethod::Mle
        },
        estimator: est,
        confidence: Some(cfg.strength.confidence),
        ..WeibullOptions::default()
    };
    let mut add = |source: &str, s: &[f64]| {
        if s.len() < 2 {
            return;
        }
        if let (Ok(w), Ok((sorted, ps))) = (
            grainbreak_stats::weibull_fit(s, &opts),
            grainbreak_stats::survival_probabilities(s, est),
        ) {
            r.weibull.push(WeibullSummary {
                source: source.into(),
                m: w.m,
                sigma0_pa: w.sigma0,
                m_ci: w.m_ci.unwrap_or([f64::NAN; 2]),
                sigma0_ci_pa: w.sigma0_ci.unwrap_or([f64::NAN; 2]),
                n: w.n,
                method: w.method.name().into(),
                strengths_pa: sorted,
                survival: ps,
                estimator: est.name().into(),
            });
        }
    };
    add("simulation", &strengths);
    if let Some(c) = r.calibration.clone() {
        let of = |labels: &[u32]| -> Vec<f64> {
            r.grains
                .iter()
                .filter(|g| labels.contains(&g.label))
                .filter_map(|g| g.crush.as_ref())
                .map(|c| c.sigma_f_pa)
                .filter(|s| s.is_finite() && *s > 0.0)
                .collect()
        };
        let (cal, val) = (of(&c.calibration_labels), of(&c.validation_labels));
        add("calibration half", &cal);
        add("validation half", &val);
    }
    let lab = r.lab_strengths_pa.clone();
    add("lab", &lab);
    let crushed: Vec<&GrainRecord> = r.grains.iter().filter(|g| g.crush.is_some()).collect();
    let before: Vec<&GrainRecord> = r.grains.iter().filter(|g| g.selected).collect();
    let col = |gs: &[&GrainRecord], f: fn(&Morphology) -> f64| {
        gs.iter().map(|g| f(&g.morphology)).collect::<Vec<f64>>()
    };
    let fr_col = |f: fn(&Morphology) -> f64| {
        r.fragments
            .iter()
            .filter(|x| x.n_blocks >= 2)
            .map(|x| f(&x.morphology))
            .collect::<Vec<f64>>()
    };
    let d_mm = |m: &Morphology| m.d_eq_m * 1e3;
    let fd = |m: &Morphology| m.fd;
    let lin_exp = [Model::Linear, Model::Exp, Model::ExpLoglin];
    let mut fits = Vec::new();
    fits.extend(fit(
        "fd_vs_d_before",
        "d_mm",
        "fd",
        &col(&before, d_mm),
        &col(&before, fd),
        &lin_exp,
    ));
    fits.extend(fit(
        "fd_vs_d_after",
        "d_mm",
        "fd",
        &fr_col(d_mm),
        &fr_col(fd),
        &lin_exp,
    ));
    let sig: Vec<f64> = crushed
        .iter()
        .map(|g| g.crush.as_ref().unwrap().sigma_f_pa / 1e6)
        .collect();
    fits.extend(fit(
        "strength_vs_fd",
        "fd",
        "sigma_f_mpa",
        &col(&crushed, fd),
        &sig,
        &lin_exp,
    ));
    for (name, f) in [
        ("ei", (|m: &Morphology| m.ei) as fn(&Morphology) -> f64),
        ("fi", |m: &Morphology| m.fi),
        ("si", |m: &Morphology| m.si),
    ] {
        fits.extend(fit(
            &format!("{name}_vs_fd_before"),
            "fd",
            name,
            &col(&before, fd),
            &col(&before, f),
            &[Model::Linear, Model::Exp],
        ));
        fits.extend(fit(
            &format!("{name}_vs_fd_after"),
            "fd",
            name,
            &fr_col(fd),
            &fr_col(f),
            &[Model::Linear, Model::Exp],
        ));
    }
    r.fits = fits;
    let mut comparisons = Vec::new();
    let mut compare =
        |relation: &str, before: (Vec<f64>, Vec<f64>), after: (Vec<f64>, Vec<f64>)| {
            let clean = |(x, y): (Vec<f64>, Vec<f64>)| -> (Vec<f64>, Vec<f64>) {
                x.into_iter()
                    .zip(y)
                    .filter(|(a, b)| a.is_finite() && b.is_finite())
                    .unzip()
            };
            let (b, a) = (clean(before), clean(after));
            if let Ok(c) =
                grainbreak_stats::compare_two_groups(Model::Linear, (&b.0, &b.1), (&a.0, &a.1))
            {
                comparisons.push(crate::results::ComparisonRecord {
                    relation: relation.into(),
                    model: Model::Linear.name().into(),
                    f_statistic: c.f_statistic,
                    df_num: c.df_num,
                    df_den: c.df_den,
                    p_value: c.p_value,
                    n_before: b.0.len(),
                    n_after: a.0.len(),
                });
            }
        };
    compare(
        "fd_vs_d",
        (col(&before, d_mm), col(&before, fd)),
        (fr_col(d_mm), fr_col(fd)),
    );
    for (name, f) in [
        ("ei", (|m: &Morphology| m.ei) as fn(&Morphology) -> f64),
        ("fi", |m: &Morphology| m.fi),
        ("si", |m: &Morphology| m.si),
    ] {
        compare(
            &format!("{name}_vs_fd"),
            (col(&before, fd), col(&before, f)),
            (fr_col(fd), fr_col(f)),
        );
    }
    r.comparisons = comparisons;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::FragmentRecord;

    fn morph(d_mm: f64, fd: f64) -> Morphology {
        Morphology {
            d_eq_m: d_mm * 1e-3,
            fd,
            ei: 0.8,
            fi: 0.7,
            si: 0.9,
            ..Default::default()
        }
    }

    #[test]
    fn before_after_comparison_separates_different_lines_only() {
        // Grains: F_D = 2.5 + 0.1 d; fragments: F_D = 2.9 - 0.3 d (small alternating noise).
        let run = |after: fn(f64) -> f64| {
            let mut r = StudyResults::default();
            for i in 0..8 {
                let d = 1.2 + 0.1 * i as f64;
                let e = if i % 2 == 0 { 0.01 } else { -0.01 };
                r.grains.push(GrainRecord {
                    label: i + 1,
                    morphology: morph(d, 2.5 + 0.1 * d + e),
                    selected: true,
                    ..Default::default()
                });
            }
            for i in 0..10 {
                let d = 0.2 + 0.1 * i as f64;
                let e = if i % 2 == 0 { 0.01 } else { -0.01 };
                r.fragments.push(FragmentRecord {
                    parent_label: 1,
                    fragment_id: i,
                    n_blocks: 3,
                    morphology: morph(d, after(d) + e),
                });
            }
            analyse(&mut r, &StudyConfig::default());
            r.comparisons
                .iter()
                .find(|c| c.relation == "fd_vs_d")
                .cloned()
                .expect("fd_vs_d comparison")
        };
        let differ = run(|d| 2.9 - 0.3 * d);
        assert!(differ.p_value < 1e-6, "{differ:?}");
        assert_eq!(
            (
                differ.n_before,
                differ.n_after,
                differ.df_num,
                differ.df_den
            ),
            (8, 10, 2, 14)
        );
        let same = run(|d| 2.5 + 0.1 * d);
        assert!(same.p_value > 0.05, "{same:?}");
    }
}
