//! Survival probability of a set of grain strengths (empirical "plotting positions").

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{check_positive, Result, StatsError};

/// How the survival probability P_s of the i-th weakest of N strengths is estimated.
///
/// The paper (Eq. 3) does not discuss the choice, yet the least-squares Weibull modulus
/// depends on it by ~15 % on 63 glass-fibre strengths (README of the glass-fibre data), so
/// every estimator is offered and the one used is reported with the fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SurvivalEstimator {
    /// Paper Eq. 3 as written: P_s(sigma_c) = #(sigma_f >= sigma_c) / N_t. Tied strengths
    /// share one value. The weakest grain gets P_s = 1, where ln(-ln P_s) is -infinity:
    /// [`linearised_points`] leaves such points out of the least-squares fit (P_s = 0
    /// cannot occur with `>=`, but would be left out the same way).
    Paper,
    /// Eq. 3 with ties broken by rank: P_s = (N - i + 1) / N. Identical to `Paper` for
    /// distinct strengths; it is what `reference_fits_scipy.json` of the glass-fibre data
    /// computes ("paper def"), whose 63 values contain ties.
    PaperRank,
    /// Mean rank (Weibull 1939 plotting position): P_s = 1 - i / (N + 1).
    MeanRank,
    /// Hazen: P_s = 1 - (i - 0.5) / N.
    Hazen,
    /// Bernard's median-rank approximation: P_s = 1 - (i - 0.3) / (N + 0.4).
    Bernard,
}

impl SurvivalEstimator {
    /// All estimators, in the order they are documented.
    pub const ALL: [SurvivalEstimator; 5] = [
        SurvivalEstimator::Paper,
        SurvivalEstimator::PaperRank,
        SurvivalEstimator::MeanRank,
        SurvivalEstimator::Hazen,
        SurvivalEstimator::Bernard,
    ];

    /// The name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            SurvivalEstimator::Paper => "paper",
            SurvivalEstimator::PaperRank => "paper-rank",
            SurvivalEstimator::MeanRank => "mean-rank",
            SurvivalEstimator::Hazen => "hazen",
            SurvivalEstimator::Bernard => "bernard",
        }
    }
}

impl fmt::Display for SurvivalEstimator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SurvivalEstimator {
    type Err = StatsError;
    fn from_str(s: &str) -> Result<Self> {
        SurvivalEstimator::ALL
            .into_iter()
            .find(|e| e.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| StatsError::InvalidParameter {
                name: "survival estimator",
                value: s.to_string(),
                reason: "expected one of paper, paper-rank, mean-rank, hazen, bernard".into(),
            })
    }
}

/// Sorts the strengths ascending and returns them with their survival probability under
/// `estimator` (see [`SurvivalEstimator`] for each formula). Strengths must be finite and > 0.
pub fn survival_probabilities(
    strengths: &[f64],
    estimator: SurvivalEstimator,
) -> Result<(Vec<f64>, Vec<f64>)> {
    if strengths.is_empty() {
        return Err(StatsError::TooFewValues {
            what: "survival probability",
            needed: 1,
            got: 0,
        });
    }
    check_positive(strengths, "strength")?;
    let mut s = strengths.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len() as f64;
    let ps = match estimator {
        SurvivalEstimator::Paper => {
            // #(sigma >= s[i]) = N - (index of the first value equal to s[i]).
            let mut out = vec![0.0; s.len()];
            let mut first = 0;
            for i in 0..s.len() {
                if s[i] != s[first] {
                    first = i;
                }
                out[i] = (s.len() - first) as f64 / n;
            }
            out
        }
        _ => (1..=s.len())
            .map(|i| {
                let i = i as f64;
                match estimator {
                    SurvivalEstimator::PaperRank => (n - i + 1.0) / n,
                    SurvivalEstimator::MeanRank => 1.0 - i / (n + 1.0),
                    SurvivalEstimator::Hazen => 1.0 - (i - 0.5) / n,
                    SurvivalEstimator::Bernard => 1.0 - (i - 0.3) / (n + 0.4),
                    SurvivalEstimator::Paper => unreachable!(),
                }
            })
            .collect(),
    };
    Ok((s, ps))
}

/// The Weibull-plot coordinates x = ln sigma, y = ln(ln(1 / P_s)) of sorted strengths and
/// survival probabilities, leaving out points with P_s = 1 or P_s = 0 where y is infinite
/// (the paper estimator's weakest grain). Returns (x, y) of the points kept.
pub fn linearised_points(sorted: &[f64], ps: &[f64]) -> (Vec<f64>, Vec<f64>) {
    sorted
        .iter()
        .zip(ps)
        .filter(|(_, &p)| p > 0.0 && p < 1.0)
        .map(|(&s, &p)| (s.ln(), (-p.ln()).ln()))
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas() {
        let s = [3.0, 1.0, 2.0, 2.0];
        let (sorted, p) = survival_probabilities(&s, SurvivalEstimator::Paper).unwrap();
        assert_eq!(sorted, vec![1.0, 2.0, 2.0, 3.0]);
        assert_eq!(p, vec![1.0, 0.75, 0.75, 0.25]);
        let (_, p) = survival_probabilities(&s, SurvivalEstimator::PaperRank).unwrap();
        assert_eq!(p, vec![1.0, 0.75, 0.5, 0.25]);
        let (_, p) = survival_probabilities(&s, SurvivalEstimator::MeanRank).unwrap();
        assert_eq!(p, vec![0.8, 0.6, 0.4, 0.19999999999999996]);
        let (_, p) = survival_probabilities(&s, SurvivalEstimator::Hazen).unwrap();
        assert_eq!(p, vec![0.875, 0.625, 0.375, 0.125]);
        let (_, p) = survival_probabilities(&s, SurvivalEstimator::Bernard).unwrap();
        assert!((p[0] - (1.0 - 0.7 / 4.4)).abs() < 1e-15);
        assert!((p[3] - (1.0 - 3.7 / 4.4)).abs() < 1e-15);
    }

    #[test]
    fn linearise_drops_ps_one() {
        let (sorted, p) =
            survival_probabilities(&[1.0, 2.0, 4.0], SurvivalEstimator::Paper).unwrap();
        let (x, y) = linearised_points(&sorted, &p);
        assert_eq!(x.len(), 2);
        assert!((x[0] - 2f64.ln()).abs() < 1e-15);
        assert!((y[0] - (1.5f64).ln().ln()).abs() < 1e-15);
    }

    #[test]
    fn bad_input() {
        assert!(survival_probabilities(&[], SurvivalEstimator::Hazen).is_err());
        assert!(survival_probabilities(&[1.0, -1.0], SurvivalEstimator::Hazen).is_err());
        assert!(survival_probabilities(&[1.0, f64::NAN], SurvivalEstimator::Hazen).is_err());
        assert!("median".parse::<SurvivalEstimator>().is_err());
        assert_eq!(
            "Mean-Rank".parse::<SurvivalEstimator>().unwrap(),
            SurvivalEstimator::MeanRank
        );
    }
}
