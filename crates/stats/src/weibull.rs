//! Two-parameter Weibull distribution of strengths: fits, confidence intervals, curves.
//!
//! P_s(sigma) = exp(-(sigma / sigma0)^m) (paper Eq. 4; Weibull 1951). Fits:
//! - maximum likelihood ([`weibull_mle`]; ASTM C1239 section 11, identical to scipy's
//!   `weibull_min.fit(data, floc=0)`), optionally with the small-sample unbiasing factor of
//!   [`mle_unbiasing_factor`];
//! - least squares on the Weibull plot ([`weibull_lsq`]), with any [`SurvivalEstimator`].
//!
//! Confidence intervals: profile likelihood ratio for the MLE ([`weibull_lr_ci`]) or a
//! seeded percentile bootstrap for either method ([`weibull_bootstrap_ci`]).

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::error::{check_positive, Result, StatsError};
use crate::survival::{linearised_points, survival_probabilities, SurvivalEstimator};

/// Which fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WeibullMethod {
    /// Maximum likelihood (the default: least biased and no plotting-position choice).
    Mle,
    /// Least squares of ln ln(1/P_s) on ln sigma.
    Lsq,
}

impl WeibullMethod {
    /// Name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            WeibullMethod::Mle => "mle",
            WeibullMethod::Lsq => "lsq",
        }
    }
}

impl fmt::Display for WeibullMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for WeibullMethod {
    type Err = StatsError;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "mle" => Ok(WeibullMethod::Mle),
            "lsq" => Ok(WeibullMethod::Lsq),
            _ => Err(StatsError::InvalidParameter {
                name: "Weibull method",
                value: s.to_string(),
                reason: "expected mle or lsq".into(),
            }),
        }
    }
}

/// How confidence intervals are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CiMethod {
    /// Profile likelihood ratio (MLE only): the set of values whose profile log-likelihood
    /// is within chi2_1(level) / 2 of the maximum. Deterministic, no resampling.
    LikelihoodRatio,
    /// Percentile bootstrap: resample the strengths with replacement, refit with the same
    /// method, take the (1 -/+ level) / 2 quantiles. Deterministic for a given seed.
    Bootstrap,
}

impl CiMethod {
    /// Name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            CiMethod::LikelihoodRatio => "likelihood-ratio",
            CiMethod::Bootstrap => "bootstrap",
        }
    }
}

impl FromStr for CiMethod {
    type Err = StatsError;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "likelihood-ratio" | "lr" | "likelihood" => Ok(CiMethod::LikelihoodRatio),
            "bootstrap" => Ok(CiMethod::Bootstrap),
            _ => Err(StatsError::InvalidParameter {
                name: "confidence-interval method",
                value: s.to_string(),
                reason: "expected likelihood-ratio or bootstrap".into(),
            }),
        }
    }
}

/// Options of [`weibull_fit`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WeibullOptions {
    /// Fit method.
    pub method: WeibullMethod,
    /// Plotting position for `Lsq` (ignored by `Mle`).
    pub estimator: SurvivalEstimator,
    /// Multiply the MLE modulus by [`mle_unbiasing_factor`] (MLE only).
    pub unbiased: bool,
    /// Confidence level of the intervals in (0, 1), or `None` for no intervals.
    pub confidence: Option<f64>,
    /// Interval method; `LikelihoodRatio` is only defined for `Mle`.
    pub ci_method: CiMethod,
    /// Bootstrap replicates.
    pub bootstrap_replicates: usize,
    /// Bootstrap seed.
    pub seed: u64,
}

impl Default for WeibullOptions {
    fn default() -> Self {
        WeibullOptions {
            method: WeibullMethod::Mle,
            estimator: SurvivalEstimator::Hazen,
            unbiased: false,
            confidence: Some(0.95),
            ci_method: CiMethod::LikelihoodRatio,
            bootstrap_replicates: 2000,
            seed: 1,
        }
    }
}

/// Result of a Weibull fit. JSON keys: `m`, `sigma0` (unit of the input strengths),
/// `method`, `n`, `m_ci`, `sigma0_ci`, and the details that make it reproducible.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WeibullFit {
    /// Weibull modulus (after unbiasing, if requested).
    pub m: f64,
    /// Characteristic strength (P_s = 1/e), same unit as the input strengths.
    pub sigma0: f64,
    /// `mle` or `lsq`.
    pub method: WeibullMethod,
    /// Number of strengths.
    pub n: usize,
    /// Points used by the fit (< n for `lsq` with the paper estimator, which drops P_s = 1).
    pub n_used: usize,
    /// Plotting position (`lsq` only).
    pub estimator: Option<SurvivalEstimator>,
    /// Whether the modulus was multiplied by the unbiasing factor.
    pub unbiased: bool,
    /// The factor used (1 when not unbiased).
    pub unbiasing_factor: f64,
    /// Modulus before unbiasing.
    pub m_raw: f64,
    /// Confidence level of the intervals.
    pub confidence: Option<f64>,
    /// `likelihood-ratio` or `bootstrap`.
    pub ci_method: Option<CiMethod>,
    /// Interval of m (for the true m; not shifted by the unbiasing factor).
    pub m_ci: Option<[f64; 2]>,
    /// Interval of sigma0.
    pub sigma0_ci: Option<[f64; 2]>,
    /// Bootstrap seed and replicates, when a bootstrap was run.
    pub bootstrap_seed: Option<u64>,
    /// Bootstrap replicates.
    pub bootstrap_replicates: Option<usize>,
    /// Log-likelihood of the data at (m, sigma0).
    pub log_likelihood: f64,
    /// R^2 of the Weibull-plot line (`lsq` only).
    pub r2: Option<f64>,
}

/// Survival probability P_s = exp(-(sigma / sigma0)^m) (paper Eq. 4); 1 for sigma <= 0.
pub fn weibull_survival(sigma: f64, m: f64, sigma0: f64) -> f64 {
    if sigma <= 0.0 {
        1.0
    } else {
        (-(sigma / sigma0).powf(m)).exp()
    }
}

/// Failure probability (CDF) 1 - P_s, computed with `exp_m1` so it stays accurate far in
/// the lower tail.
pub fn weibull_cdf(sigma: f64, m: f64, sigma0: f64) -> f64 {
    if sigma <= 0.0 {
        0.0
    } else {
        -(-(sigma / sigma0).powf(m)).exp_m1()
    }
}

/// Probability density (m / sigma0) (sigma / sigma0)^(m-1) exp(-(sigma / sigma0)^m).
pub fn weibull_pdf(sigma: f64, m: f64, sigma0: f64) -> f64 {
    if sigma <= 0.0 {
        return 0.0;
    }
    let t = sigma / sigma0;
    m / sigma0 * t.powf(m - 1.0) * (-t.powf(m)).exp()
}

/// The survival curve at `n_points` strengths spaced evenly from `sigma_min` to
/// `sigma_max` (for plotting the fitted line over the data). Returns (sigma, P_s).
pub fn weibull_survival_curve(
    m: f64,
    sigma0: f64,
    sigma_min: f64,
    sigma_max: f64,
    n_points: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    check_params(m, sigma0)?;
    if !(sigma_min.is_finite() && sigma_max.is_finite() && sigma_min < sigma_max) || n_points < 2 {
        return Err(StatsError::InvalidParameter {
            name: "curve range",
            value: format!("{sigma_min}..{sigma_max} ({n_points} points)"),
            reason: "need finite sigma_min < sigma_max and at least 2 points".into(),
        });
    }
    let step = (sigma_max - sigma_min) / (n_points - 1) as f64;
    let s: Vec<f64> = (0..n_points).map(|i| sigma_min + step * i as f64).collect();
    let p = s.iter().map(|&x| weibull_survival(x, m, sigma0)).collect();
    Ok((s, p))
}

fn check_params(m: f64, sigma0: f64) -> Result<()> {
    for (name, v) in [("Weibull modulus m", m), ("sigma0", sigma0)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(StatsError::InvalidParameter {
                name,
                value: v.to_string(),
                reason: "must be finite and > 0".into(),
            });
        }
    }
    Ok(())
}

/// Log-likelihood of strengths under Weibull(m, sigma0):
/// n ln m - n m ln sigma0 + (m - 1) sum ln x - sum (x / sigma0)^m.
pub fn weibull_log_likelihood(strengths: &[f64], m: f64, sigma0: f64) -> f64 {
    let n = strengths.len() as f64;
    let sum_ln: f64 = strengths.iter().map(|x| x.ln()).sum();
    let sum_pow: f64 = strengths
        .iter()
        .map(|x| (m * (x / sigma0).ln()).exp())
        .sum();
    n * m.ln() - n * m * sigma0.ln() + (m - 1.0) * sum_ln - sum_pow
}

/// Centred logs u_i = ln x_i - mean(ln x) and mean(ln x). The MLE equations are invariant
/// to the scale of x, so working on u keeps x^m representable for any unit (Pa or MPa)
/// and any m.
fn centred_logs(strengths: &[f64]) -> (Vec<f64>, f64) {
    let ln: Vec<f64> = strengths.iter().map(|x| x.ln()).collect();
    let mean = ln.iter().sum::<f64>() / ln.len() as f64;
    (ln.iter().map(|l| l - mean).collect(), mean)
}

/// ln sum exp(m u_i), stably.
fn log_sum_exp(u: &[f64], m: f64) -> f64 {
    let max = u.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(m * b));
    max + u.iter().map(|&v| (m * v - max).exp()).sum::<f64>().ln()
}

/// Profile equation g(m) = sum w_i u_i - 1/m with w_i = e^(m u_i) / sum e^(m u_j), and its
/// derivative g'(m) = Var_w(u) + 1/m^2 > 0 (so g has one root).
fn profile_equation(u: &[f64], m: f64) -> (f64, f64) {
    let max = u.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(m * b));
    let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for &v in u {
        let w = (m * v - max).exp();
        s0 += w;
        s1 += w * v;
        s2 += w * v * v;
    }
    let mean = s1 / s0;
    let var = (s2 / s0 - mean * mean).max(0.0);
    (mean - 1.0 / m, var + 1.0 / (m * m))
}

fn validate_sample(strengths: &[f64]) -> Result<()> {
    if strengths.len() < 2 {
        return Err(StatsError::TooFewValues {
            what: "Weibull fit",
            needed: 2,
            got: strengths.len(),
        });
    }
    check_positive(strengths, "strength")?;
    let first = strengths[0];
    if strengths.iter().all(|&x| x == first) {
        return Err(StatsError::Degenerate {
            what: "Weibull fit",
            value: first,
        });
    }
    Ok(())
}

/// Maximum-likelihood estimate (m, sigma0) of a two-parameter Weibull (location 0).
///
/// Solves the profile equation for m (ASTM C1239 Eq. 14; Cohen 1965)
///   sum x^m ln x / sum x^m - 1/m - mean(ln x) = 0
/// by Newton's method safeguarded with bisection on a bracket (the left side is strictly
/// increasing in m, from -infinity to max ln x - mean ln x > 0, so the root is unique and
/// the bracket always exists), then sigma0 = (mean x^m)^(1/m). Needs >= 2 strengths, not
/// all equal. Agrees with scipy `weibull_min.fit(x, floc=0)` to ~1e-9.
pub fn weibull_mle(strengths: &[f64]) -> Result<(f64, f64)> {
    validate_sample(strengths)?;
    let (u, mean_ln) = centred_logs(strengths);
    // Start from the moment estimate: sd(ln x) = pi / (m sqrt 6) for a Weibull variable.
    let sd = (u.iter().map(|v| v * v).sum::<f64>() / u.len() as f64).sqrt();
    let mut m = std::f64::consts::PI / (6f64.sqrt() * sd);
    let (mut lo, mut hi) = (m, m);
    while profile_equation(&u, lo).0 > 0.0 {
        lo *= 0.5;
        if lo < 1e-300 {
            return Err(no_conv("bracketing the modulus from below"));
        }
    }
    while profile_equation(&u, hi).0 < 0.0 {
        hi *= 2.0;
        if hi > 1e300 {
            return Err(no_conv("bracketing the modulus from above"));
        }
    }
    for _ in 0..500 {
        let (g, dg) = profile_equation(&u, m);
        if g == 0.0 {
            break;
        }
        if g < 0.0 {
            lo = m;
        } else {
            hi = m;
        }
        let newton = m - g / dg;
        let next = if newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        let done = (next - m).abs() <= 1e-15 * m || hi - lo <= 1e-15 * m;
        m = next;
        if done {
            break;
        }
    }
    let ln_sigma0 = mean_ln + (log_sum_exp(&u, m) - (u.len() as f64).ln()) / m;
    Ok((m, ln_sigma0.exp()))
}

fn no_conv(detail: &str) -> StatsError {
    StatsError::NoConvergence {
        what: "Weibull maximum likelihood",
        detail: detail.to_string(),
    }
}

/// Small-sample unbiasing factor of the MLE modulus: m_unbiased = m_MLE * (N - 2) / (N - 0.68)
/// (Ross 1996, "Bias and standard deviation due to Weibull parameter estimation for small
/// data sets", J. Test. Eval. 24(6); a closed form of the tabulated unbiasing factors of
/// ASTM C1239, which gives 0.955 at N = 30). The MLE m is biased high (+4.7 % at N = 30)
/// because m_hat / m has a pivotal, right-skewed distribution; the factor makes it about
/// mean-unbiased. Checked against a Monte Carlo estimate of 1/E[m_hat/m] (20000 samples per
/// N, bench/weibull/reference_values.py): 0.692 / 0.848 / 0.929 / 0.953 / 0.976 at
/// N = 5 / 10 / 20 / 30 / 60, against 0.694 / 0.858 / 0.932 / 0.955 / 0.978 here.
/// Defined for N >= 3.
pub fn mle_unbiasing_factor(n: usize) -> Result<f64> {
    if n < 3 {
        return Err(StatsError::TooFewValues {
            what: "MLE unbiasing factor",
            needed: 3,
            got: n,
        });
    }
    let n = n as f64;
    Ok((n - 2.0) / (n - 0.68))
}

/// Least-squares line through the Weibull plot: y = ln ln(1/P_s) regressed on
/// x = ln sigma (y on x, as in the paper's Fig. 8 and the ASTM/ISO "linear regression"
/// method), so m = slope and sigma0 = exp(-intercept / m). Points with P_s = 1 or 0 are
/// left out (see [`linearised_points`]). Returns (m, sigma0, R^2 of the line, points used).
pub fn weibull_lsq(
    strengths: &[f64],
    estimator: SurvivalEstimator,
) -> Result<(f64, f64, f64, usize)> {
    validate_sample(strengths)?;
    let (sorted, ps) = survival_probabilities(strengths, estimator)?;
    let (x, y) = linearised_points(&sorted, &ps);
    if x.len() < 2 {
        return Err(StatsError::TooFewValues {
            what: "Weibull least squares (points with 0 < P_s < 1)",
            needed: 2,
            got: x.len(),
        });
    }
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let syy: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    if sxx == 0.0 {
        return Err(StatsError::Degenerate {
            what: "Weibull least squares",
            value: sorted[0],
        });
    }
    let m = sxy / sxx;
    if m.is_nan() || m <= 0.0 {
        return Err(StatsError::NoConvergence {
            what: "Weibull least squares",
            detail: format!("slope {m} is not positive"),
        });
    }
    let intercept = my - m * mx;
    let r2 = if syy > 0.0 {
        sxy * sxy / (sxx * syy)
    } else {
        1.0
    };
    Ok((m, (-intercept / m).exp(), r2, x.len()))
}

/// Profile log-likelihood of m (sigma0 maximised out: sigma0(m)^m = mean x^m):
/// l_p(m) = n ln m - n ln(mean x^m) + (m - 1) sum ln x - n.
fn profile_ll_m(u: &[f64], mean_ln: f64, m: f64) -> f64 {
    let n = u.len() as f64;
    let ln_mean_pow = log_sum_exp(u, m) - n.ln() + m * mean_ln;
    n * m.ln() - n * ln_mean_pow + (m - 1.0) * n * mean_ln - n
}

/// Profile log-likelihood of sigma0 (m maximised out). For fixed sigma0, with
/// z_i = ln(x_i / sigma0), dl/dm = n/m + sum z - sum z e^(m z) decreases strictly in m,
/// so its root is found by bisection on ln m.
fn profile_ll_sigma0(strengths: &[f64], sigma0: f64) -> f64 {
    let n = strengths.len() as f64;
    let z: Vec<f64> = strengths.iter().map(|x| (x / sigma0).ln()).collect();
    let sum_z: f64 = z.iter().sum();
    let score = |m: f64| n / m + sum_z - z.iter().map(|&v| v * (m * v).exp()).sum::<f64>();
    let (mut lo, mut hi) = (1e-3f64, 1.0f64);
    while score(lo) < 0.0 && lo > 1e-300 {
        lo *= 0.1;
    }
    while score(hi) > 0.0 && hi < 1e300 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if score(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi / lo - 1.0 < 1e-14 {
            break;
        }
    }
    weibull_log_likelihood(strengths, (lo * hi).sqrt(), sigma0)
}

/// Finds the end of the likelihood-ratio interval above (`up`) or below `t_hat`: where the
/// deviance 2 (l_max - l(t)) crosses `q`. Brackets in log space with doubling steps (the
/// profile of sigma0 falls off only like -n ln ln sigma0 for small, widely spread samples,
/// so fixed steps can fail to reach it), then bisects. When t leaves the floating-point
/// range before the deviance reaches `q`, the interval is open on that side: 0 or infinity.
fn lr_bound(dev: impl Fn(f64) -> f64, t_hat: f64, up: bool, q: f64) -> Result<f64> {
    let lt = t_hat.ln();
    let sign = if up { 1.0 } else { -1.0 };
    let at = |off: f64| (lt + sign * off).exp();
    let (mut inner, mut outer) = (0.0f64, 0.01f64);
    loop {
        let t = at(outer);
        if !t.is_finite() || t == 0.0 {
            return Ok(if up { f64::INFINITY } else { 0.0 });
        }
        let d = dev(t);
        if d.is_nan() {
            return Err(StatsError::NoConvergence {
                what: "likelihood-ratio interval",
                detail: format!("the profile likelihood is not finite at {t}"),
            });
        }
        if d >= q {
            break;
        }
        inner = outer;
        outer *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (inner + outer);
        if dev(at(mid)) < q {
            inner = mid;
        } else {
            outer = mid;
        }
        if outer - inner <= 1e-13 {
            break;
        }
    }
    Ok(at(0.5 * (inner + outer)))
}

fn check_confidence(level: f64) -> Result<()> {
    if !(level > 0.0 && level < 1.0) {
        return Err(StatsError::InvalidParameter {
            name: "confidence level",
            value: level.to_string(),
            reason: "must be strictly between 0 and 1 (e.g. 0.95)".into(),
        });
    }
    Ok(())
}

/// Profile-likelihood-ratio confidence intervals of m and sigma0 at `level` (e.g. 0.95):
/// {theta : 2 (l(m_hat, s_hat) - l_profile(theta)) <= chi2_1^-1(level)} (Meeker & Escobar
/// 1998, Statistical Methods for Reliability Data, section 8.3). Better coverage than the
/// Wald interval at small N because it follows the skewed likelihood. Returns (m_ci, sigma0_ci).
/// An end beyond the floating-point range (a few widely spread values) is 0 or infinity,
/// which JSON writes as null: the data do not bound the parameter on that side.
/// An end beyond the floating-point range (a few widely spread values) is 0 or infinity,
/// which JSON writes as null: the data do not bound the parameter on that side.
pub fn weibull_lr_ci(strengths: &[f64], level: f64) -> Result<([f64; 2], [f64; 2])> {
    check_confidence(level)?;
    let (m_hat, s_hat) = weibull_mle(strengths)?;
    let q = ChiSquared::new(1.0)
        .map_err(|e| StatsError::InvalidParameter {
            name: "chi-squared",
            value: "1".into(),
            reason: e.to_string(),
        })?
        .inverse_cdf(level);
    let (u, mean_ln) = centred_logs(strengths);
    let l_max = weibull_log_likelihood(strengths, m_hat, s_hat);
    let dev_m = |m: f64| 2.0 * (l_max - profile_ll_m(&u, mean_ln, m));
    let dev_s = |s: f64| 2.0 * (l_max - profile_ll_sigma0(strengths, s));
    let m_ci = [
        lr_bound(dev_m, m_hat, false, q)?,
        lr_bound(dev_m, m_hat, true, q)?,
    ];
    let s_ci = [
        lr_bound(dev_s, s_hat, false, q)?,
        lr_bound(dev_s, s_hat, true, q)?,
    ];
    Ok((m_ci, s_ci))
}

/// Percentile-bootstrap intervals of (m, sigma0) at `level`: `replicates` resamples with
/// replacement (ChaCha8 seeded with `seed`, so the result is reproducible on any machine),
/// each refitted with `fit`; resamples where the fit is undefined (all values equal) are
/// skipped and counted. Quantiles by linear interpolation (numpy's default). Efron &
/// Tibshirani 1993, ch. 13.
pub fn weibull_bootstrap_ci(
    strengths: &[f64],
    level: f64,
    replicates: usize,
    seed: u64,
    fit: impl Fn(&[f64]) -> Result<(f64, f64)>,
) -> Result<([f64; 2], [f64; 2])> {
    check_confidence(level)?;
    validate_sample(strengths)?;
    if replicates < 100 {
        return Err(StatsError::InvalidParameter {
            name: "bootstrap replicates",
            value: replicates.to_string(),
            reason: "need at least 100 for a percentile interval".into(),
        });
    }
    // 1e5 resamples fix a 95 % percentile to ~0.1 % of its width; more only costs time.
    if replicates > 100_000 {
        return Err(StatsError::InvalidParameter {
            name: "bootstrap replicates",
            value: replicates.to_string(),
            reason: "at most 100000 (the percentiles are settled long before)".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = strengths.len();
    let mut sample = vec![0.0; n];
    let (mut ms, mut ss) = (
        Vec::with_capacity(replicates),
        Vec::with_capacity(replicates),
    );
    for _ in 0..replicates {
        for v in sample.iter_mut() {
            *v = strengths[rng.random_range(0..n)];
        }
        if let Ok((m, s)) = fit(&sample) {
            ms.push(m);
            ss.push(s);
        }
    }
    if ms.len() < replicates / 2 {
        return Err(StatsError::NoConvergence {
            what: "bootstrap",
            detail: format!(
                "only {} of {replicates} resamples could be fitted",
                ms.len()
            ),
        });
    }
    let a = (1.0 - level) / 2.0;
    Ok((
        [quantile(&mut ms, a), quantile(&mut ms, 1.0 - a)],
        [quantile(&mut ss, a), quantile(&mut ss, 1.0 - a)],
    ))
}

/// Linear-interpolation quantile (numpy `method="linear"`).
pub(crate) fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let h = (v.len() - 1) as f64 * p;
    let (i, f) = (h.floor() as usize, h - h.floor());
    if i + 1 < v.len() {
        v[i] + f * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

/// Fits a two-parameter Weibull with `opts` and, if `opts.confidence` is set, computes
/// intervals. This is what the CLI and the study call; see the module docs for methods.
/// The survival probability is P_s = exp(-(sigma / sigma_0)^m) (the paper's Eq. 4).
///
/// # Examples
///
/// Strengths placed exactly on a Weibull line at the mean-rank plotting positions
/// P_s,i = 1 - i / (n + 1): least squares returns its m and sigma_0.
///
/// ```
/// use grainbreak_stats::{weibull_fit, SurvivalEstimator, WeibullMethod, WeibullOptions};
/// let n = 6;
/// let s: Vec<f64> = (1..=n)
///     .map(|i| {
///         let p = 1.0 - i as f64 / (n as f64 + 1.0);
///         50e6 * (-p.ln()).powf(1.0 / 3.0)
///     })
///     .collect();
/// let opts = WeibullOptions {
///     method: WeibullMethod::Lsq,
///     estimator: SurvivalEstimator::MeanRank,
///     confidence: None,
///     ..WeibullOptions::default()
/// };
/// let w = weibull_fit(&s, &opts).unwrap();
/// assert!((w.m - 3.0).abs() < 1e-9 && (w.sigma0 / 50e6 - 1.0).abs() < 1e-12);
/// ```
pub fn weibull_fit(strengths: &[f64], opts: &WeibullOptions) -> Result<WeibullFit> {
    validate_sample(strengths)?;
    if opts.unbiased && opts.method != WeibullMethod::Mle {
        return Err(StatsError::InvalidParameter {
            name: "unbiased",
            value: "true".into(),
            reason: "the unbiasing factor is defined for the maximum-likelihood modulus only"
                .into(),
        });
    }
    let factor = if opts.unbiased {
        mle_unbiasing_factor(strengths.len())?
    } else {
        1.0
    };
    let estimator = opts.estimator;
    let point = |x: &[f64]| -> Result<(f64, f64)> {
        match opts.method {
            // Raw MLE, so that both interval methods describe the same quantity.
            WeibullMethod::Mle => weibull_mle(x),
            WeibullMethod::Lsq => weibull_lsq(x, estimator).map(|(m, s, _, _)| (m, s)),
        }
    };
    let (m_raw, sigma0, r2, n_used) = match opts.method {
        WeibullMethod::Mle => {
            let (m, s) = weibull_mle(strengths)?;
            (m, s, None, strengths.len())
        }
        WeibullMethod::Lsq => {
            let (m, s, r2, used) = weibull_lsq(strengths, estimator)?;
            (m, s, Some(r2), used)
        }
    };
    let m = m_raw * factor;
    let (mut m_ci, mut sigma0_ci, mut ci_method) = (None, None, None);
    let (mut bs_seed, mut bs_reps) = (None, None);
    if let Some(level) = opts.confidence {
        let (mc, sc) = match (opts.ci_method, opts.method) {
            (CiMethod::LikelihoodRatio, WeibullMethod::Mle) => weibull_lr_ci(strengths, level)?,
            (CiMethod::LikelihoodRatio, WeibullMethod::Lsq) => {
                return Err(StatsError::InvalidParameter {
                    name: "confidence-interval method",
                    value: "likelihood-ratio".into(),
                    reason: "a likelihood interval belongs to the MLE; use bootstrap with lsq"
                        .into(),
                })
            }
            (CiMethod::Bootstrap, _) => {
                bs_seed = Some(opts.seed);
                bs_reps = Some(opts.bootstrap_replicates);
                weibull_bootstrap_ci(
                    strengths,
                    level,
                    opts.bootstrap_replicates,
                    opts.seed,
                    point,
                )?
            }
        };
        m_ci = Some(mc);
        sigma0_ci = Some(sc);
        ci_method = Some(opts.ci_method);
    }
    Ok(WeibullFit {
        m,
        sigma0,
        method: opts.method,
        n: strengths.len(),
        n_used,
        estimator: (opts.method == WeibullMethod::Lsq).then_some(estimator),
        unbiased: opts.unbiased,
        unbiasing_factor: factor,
        m_raw,
        confidence: opts.confidence,
        ci_method,
        m_ci,
        sigma0_ci,
        bootstrap_seed: bs_seed,
        bootstrap_replicates: bs_reps,
        log_likelihood: weibull_log_likelihood(strengths, m, sigma0),
        r2,
    })
}

/// Size effect on strength compared with the Weibull prediction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizeEffect {
    /// Slope b of ln sigma_f = ln a + b ln d (least squares in log space, because Weibull
    /// scatter is multiplicative).
    pub exponent: f64,
    /// Its standard error.
    pub exponent_se: Option<f64>,
    /// Prefactor a (strength at d = 1 in the unit of d).
    pub prefactor: f64,
    /// R^2 of the power law on the original strength scale.
    pub r2: Option<f64>,
    /// Weibull modulus of all strengths pooled (MLE).
    pub weibull_m: f64,
    /// -3 / m: the exponent weakest-link statistics predict for sigma_0 ~ d^(-3/m)
    /// (McDowell & Bolton 1998, Geotechnique 48(5), for grains failing in tension with
    /// the flaw population scaling with volume).
    pub predicted_exponent: f64,
}

/// Fits sigma_f = a d^b to strengths of grains of several sizes and sets b beside the
/// weakest-link prediction -3/m (see [`SizeEffect`]). A bonded-block model with fixed bond
/// parameters and block count is scale invariant, so on simulated strengths b near 0
/// rather than -3/m is the expected result (analysis.md). Needs >= 3 grains of at least
/// two different sizes.
pub fn size_effect(d: &[f64], strengths: &[f64]) -> Result<SizeEffect> {
    if d.len() != strengths.len() {
        return Err(StatsError::LengthMismatch {
            what: "sizes and strengths",
            left: d.len(),
            right: strengths.len(),
        });
    }
    check_positive(d, "grain size")?;
    check_positive(strengths, "strength")?;
    let ln_d: Vec<f64> = d.iter().map(|v| v.ln()).collect();
    let fit = crate::regression::fit_model(crate::regression::Model::ExpLoglin, &ln_d, strengths)?;
    let (m, _) = weibull_mle(strengths)?;
    Ok(SizeEffect {
        exponent: fit.b,
        exponent_se: fit.se.as_ref().map(|s| s[1]),
        prefactor: fit.a,
        r2: fit.r2,
        weibull_m: m,
        predicted_exponent: -3.0 / m,
    })
}
