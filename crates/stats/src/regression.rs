//! Regressions y = f(x) with R^2 and MSE on the original scale (paper section 4, Eqs. 10-11).
//!
//! Models: linear y = a + b x; exponential y = a e^(b x) by nonlinear least squares, and
//! separately its log-linear variant (ordinary least squares of ln y on x, which minimises
//! relative rather than absolute errors and so gives different a, b); y = a e^(b x) + c;
//! power law y = a x^b. Nonlinear fits use Levenberg-Marquardt (Marquardt 1963, with the
//! diagonal scaling of J^T J) started from the matching log-linear fit, as scipy's
//! `curve_fit` would be if given that start.
//!
//! R^2 = 1 - SS_res / SS_tot and MSE = SS_res / n, with residuals y - f(x) on the original
//! y scale for every model, including the log-linear one (paper Eqs. 10, 11).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Result, StatsError};

/// A regression model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// y = a + b x (ordinary least squares).
    Linear,
    /// y = a e^(b x), nonlinear least squares on y.
    Exp,
    /// y = a e^(b x), least squares of ln y on x (needs y > 0).
    ExpLoglin,
    /// y = a e^(b x) + c, nonlinear least squares.
    ExpOffset,
    /// y = a x^b, nonlinear least squares (needs x > 0).
    Power,
}

impl Model {
    /// All models, in the order `fit --model all` prints them.
    pub const ALL: [Model; 5] = [
        Model::Linear,
        Model::Exp,
        Model::ExpLoglin,
        Model::ExpOffset,
        Model::Power,
    ];

    /// Name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Model::Linear => "linear",
            Model::Exp => "exp",
            Model::ExpLoglin => "exp-loglin",
            Model::ExpOffset => "exp-offset",
            Model::Power => "power",
        }
    }

    /// The formula with the parameter names of [`RegressionFit`].
    pub fn formula(self) -> &'static str {
        match self {
            Model::Linear => "y = a + b*x",
            Model::Exp => "y = a*exp(b*x)",
            Model::ExpLoglin => "y = a*exp(b*x) (least squares of ln y)",
            Model::ExpOffset => "y = a*exp(b*x) + c",
            Model::Power => "y = a*x^b",
        }
    }

    fn n_params(self) -> usize {
        if self == Model::ExpOffset {
            3
        } else {
            2
        }
    }

    fn eval(self, x: f64, p: &[f64]) -> f64 {
        match self {
            Model::Linear => p[0] + p[1] * x,
            Model::Exp | Model::ExpLoglin => p[0] * (p[1] * x).exp(),
            Model::ExpOffset => p[0] * (p[1] * x).exp() + p[2],
            Model::Power => p[0] * x.powf(p[1]),
        }
    }

    /// Partial derivatives of the model with respect to the parameters, at x.
    fn gradient(self, x: f64, p: &[f64], g: &mut [f64]) {
        match self {
            Model::Linear => {
                g[0] = 1.0;
                g[1] = x;
            }
            Model::Exp | Model::ExpLoglin | Model::ExpOffset => {
                let e = (p[1] * x).exp();
                g[0] = e;
                g[1] = p[0] * x * e;
                if self == Model::ExpOffset {
                    g[2] = 1.0;
                }
            }
            Model::Power => {
                let e = x.powf(p[1]);
                g[0] = e;
                g[1] = p[0] * e * x.ln();
            }
        }
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Model {
    type Err = StatsError;
    fn from_str(s: &str) -> Result<Self> {
        Model::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| StatsError::InvalidParameter {
                name: "regression model",
                value: s.to_string(),
                reason: "expected one of linear, exp, exp-loglin, exp-offset, power".into(),
            })
    }
}

/// A fitted regression.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegressionFit {
    /// Which model.
    pub model: Model,
    /// The formula, naming a, b, c.
    pub formula: String,
    /// Parameter a.
    pub a: f64,
    /// Parameter b.
    pub b: f64,
    /// Parameter c (`exp-offset` only).
    pub c: Option<f64>,
    /// Number of points.
    pub n: usize,
    /// 1 - SS_res / SS_tot on the original scale; `None` when y is constant (SS_tot = 0).
    pub r2: Option<f64>,
    /// SS_res / n on the original scale (paper Eq. 11).
    pub mse: f64,
    /// SS_res on the original scale.
    pub sse: f64,
    /// Levenberg-Marquardt iterations (0 for closed-form fits).
    pub iterations: usize,
    /// False when the iteration limit was hit before the relative change fell below 1e-12.
    pub converged: bool,
    /// Standard errors of (a, b[, c]): square roots of the diagonal of s^2 (J^T J)^-1 with
    /// s^2 = SS_res / (n - p) at the solution (the asymptotic covariance scipy's `curve_fit`
    /// returns with `absolute_sigma=False`). For `exp-loglin` they come from the fit of ln y,
    /// with se(a) = a se(ln a) (delta method). `None` when J^T J is singular.
    pub se: Option<Vec<f64>>,
}

impl RegressionFit {
    /// The fitted curve at x.
    pub fn predict(&self, x: f64) -> f64 {
        let p = [self.a, self.b, self.c.unwrap_or(0.0)];
        self.model.eval(x, &p)
    }
}

/// Ordinary least squares y = a + b x. Returns (a, b).
fn ols(x: &[f64], y: &[f64]) -> Result<(f64, f64)> {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx == 0.0 {
        return Err(StatsError::Degenerate {
            what: "regression x values",
            value: x[0],
        });
    }
    let b = sxy / sxx;
    Ok((my - b * mx, b))
}

fn sse(model: Model, x: &[f64], y: &[f64], p: &[f64]) -> f64 {
    x.iter()
        .zip(y)
        .map(|(&xi, &yi)| (yi - model.eval(xi, p)).powi(2))
        .sum()
}

/// Solves the small dense system A d = r by Gaussian elimination with partial pivoting;
/// `None` when singular.
fn solve(mut a: Vec<Vec<f64>>, mut r: Vec<f64>) -> Option<Vec<f64>> {
    let k = r.len();
    for col in 0..k {
        let piv = (col..k).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col] == 0.0 || !a[piv][col].is_finite() {
            return None;
        }
        a.swap(col, piv);
        r.swap(col, piv);
        for row in col + 1..k {
            let f = a[row][col] / a[col][col];
            let (upper, lower) = a.split_at_mut(row);
            for (dst, src) in lower[0][col..k].iter_mut().zip(&upper[col][col..k]) {
                *dst -= f * src;
            }
            r[row] -= f * r[col];
        }
    }
    let mut d = vec![0.0; k];
    for row in (0..k).rev() {
        let s: f64 = (row + 1..k).map(|c| a[row][c] * d[c]).sum();
        d[row] = (r[row] - s) / a[row][row];
    }
    d.iter().all(|v| v.is_finite()).then_some(d)
}

/// Levenberg-Marquardt minimisation of SS_res from `p0`. Step control: a step is taken
/// only if it lowers SS_res (lambda / 10), otherwise lambda * 10 and retry; stops when
/// SS_res changes by less than 1e-12 relative or the step is below 1e-12 relative.
/// Returns (parameters, SS_res, iterations, converged).
fn levenberg_marquardt(
    model: Model,
    x: &[f64],
    y: &[f64],
    p0: &[f64],
) -> (Vec<f64>, f64, usize, bool) {
    let k = p0.len();
    let mut p = p0.to_vec();
    let mut cost = sse(model, x, y, &p);
    if !cost.is_finite() {
        return (p, f64::INFINITY, 0, false);
    }
    let mut lambda = 1e-3;
    let mut g = vec![0.0; k];
    for iter in 1..=1000 {
        let mut jtj = vec![vec![0.0; k]; k];
        let mut jtr = vec![0.0; k];
        for (&xi, &yi) in x.iter().zip(y) {
            model.gradient(xi, &p, &mut g);
            let r = yi - model.eval(xi, &p);
            for i in 0..k {
                jtr[i] += g[i] * r;
                for j in 0..k {
                    jtj[i][j] += g[i] * g[j];
                }
            }
        }
        loop {
            let mut a = jtj.clone();
            for i in 0..k {
                a[i][i] += lambda * jtj[i][i].max(1e-300);
            }
            let step = solve(a, jtr.clone());
            if let Some(d) = step {
                let trial: Vec<f64> = p.iter().zip(&d).map(|(a, b)| a + b).collect();
                let c = sse(model, x, y, &trial);
                if c.is_finite() && c <= cost {
                    let small_step = d
                        .iter()
                        .zip(&p)
                        .all(|(di, pi)| di.abs() <= 1e-12 * (pi.abs() + 1e-12));
                    let small_gain = cost - c <= 1e-12 * cost;
                    p = trial;
                    cost = c;
                    lambda = (lambda / 10.0).max(1e-15);
                    if small_step || small_gain || cost == 0.0 {
                        return (p, cost, iter, true);
                    }
                    break;
                }
            }
            lambda *= 10.0;
            if lambda > 1e20 {
                // No direction lowers SS_res any more: a (local) minimum to machine precision.
                return (p, cost, iter, true);
            }
        }
    }
    (p, cost, 1000, false)
}

fn check_xy(model: Model, x: &[f64], y: &[f64]) -> Result<()> {
    if x.len() != y.len() {
        return Err(StatsError::LengthMismatch {
            what: "regression x and y",
            left: x.len(),
            right: y.len(),
        });
    }
    // One more point than parameters, so that R^2 and MSE say something.
    let needed = model.n_params() + 1;
    if x.len() < needed {
        return Err(StatsError::TooFewValues {
            what: "regression",
            needed,
            got: x.len(),
        });
    }
    check_finite(x, "regression x")?;
    check_finite(y, "regression y")?;
    // No model's x-dependence can be identified without variation in x (power gave b = 0,
    // R^2 = 0 as if it were a fit).
    if x.iter().all(|&v| v == x[0]) {
        return Err(StatsError::Degenerate {
            what: "regression x values",
            value: x[0],
        });
    }
    if model == Model::Power {
        crate::error::check_positive(x, "power-law x")?;
    }
    if model == Model::ExpLoglin {
        crate::error::check_positive(y, "log-linear y")?;
    }
    Ok(())
}

/// sqrt(diag(s^2 (J^T J)^-1)) of `model` at `p` on data (x, y), s^2 = SS_res / (n - k).
fn standard_errors(model: Model, x: &[f64], y: &[f64], p: &[f64]) -> Option<Vec<f64>> {
    let k = p.len();
    let dof = x.len().checked_sub(k).filter(|&d| d > 0)? as f64;
    let s2 = sse(model, x, y, p) / dof;
    let mut jtj = vec![vec![0.0; k]; k];
    let mut g = vec![0.0; k];
    for &xi in x {
        model.gradient(xi, p, &mut g);
        for i in 0..k {
            for j in 0..k {
                jtj[i][j] += g[i] * g[j];
            }
        }
    }
    (0..k)
        .map(|i| {
            let mut e = vec![0.0; k];
            e[i] = 1.0;
            let col = solve(jtj.clone(), e)?;
            (col[i] >= 0.0).then(|| (col[i] * s2).sqrt())
        })
        .collect()
}

fn finish(
    model: Model,
    x: &[f64],
    y: &[f64],
    p: &[f64],
    iterations: usize,
    converged: bool,
) -> Result<RegressionFit> {
    let se = match model {
        Model::ExpLoglin => {
            let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
            standard_errors(Model::Linear, x, &ly, &[p[0].ln(), p[1]])
                .map(|se| vec![p[0] * se[0], se[1]])
        }
        _ => standard_errors(model, x, y, p),
    };
    let n = y.len() as f64;
    let ss_res = sse(model, x, y, p);
    let my = y.iter().sum::<f64>() / n;
    let ss_tot: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    // Invariant: a fit is reported only with finite coefficients, SSE and R^2. Data whose
    // squares overflow f64 (|y| or |x| near 1e154 and beyond) give inf/NaN here; printing them
    // as coefficients would pass for a result.
    if !(p.iter().all(|v| v.is_finite()) && ss_res.is_finite() && ss_tot.is_finite()) {
        return Err(StatsError::NoConvergence {
            what: "regression",
            detail: format!(
                "{}: the fit overflows double precision (coefficients {p:?}, SSE {ss_res:e}); \
                 rescale x or y (e.g. other units)",
                model.name()
            ),
        });
    }
    let se = se.filter(|v| v.iter().all(|e| e.is_finite()));
    Ok(RegressionFit {
        model,
        formula: model.formula().to_string(),
        a: p[0],
        b: p[1],
        c: p.get(2).copied(),
        n: y.len(),
        r2: (ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot),
        mse: ss_res / n,
        sse: ss_res,
        iterations,
        converged,
        se,
    })
}

/// Fits `model` to (x, y); see the module docs. Needs one more point than parameters.
pub fn fit_model(model: Model, x: &[f64], y: &[f64]) -> Result<RegressionFit> {
    check_xy(model, x, y)?;
    let all_pos_y = y.iter().all(|&v| v > 0.0);
    match model {
        Model::Linear => {
            let (a, b) = ols(x, y)?;
            finish(model, x, y, &[a, b], 0, true)
        }
        Model::ExpLoglin => {
            let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
            let (la, b) = ols(x, &ly)?;
            finish(model, x, y, &[la.exp(), b], 0, true)
        }
        Model::Exp => {
            let mut starts = vec![];
            if all_pos_y {
                let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
                let (la, b) = ols(x, &ly)?;
                starts.push(vec![la.exp(), b]);
            } else if y.iter().all(|&v| v < 0.0) {
                let ly: Vec<f64> = y.iter().map(|v| (-v).ln()).collect();
                let (la, b) = ols(x, &ly)?;
                starts.push(vec![-la.exp(), b]);
            }
            // Flat start: always valid, covers y of mixed sign.
            let my = y.iter().sum::<f64>() / y.len() as f64;
            starts.push(vec![if my != 0.0 { my } else { 1.0 }, 0.0]);
            best_of(model, x, y, &starts)
        }
        Model::Power => {
            let lx: Vec<f64> = x.iter().map(|v| v.ln()).collect();
            let mut starts = vec![];
            if all_pos_y {
                let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
                if let Ok((la, b)) = ols(&lx, &ly) {
                    starts.push(vec![la.exp(), b]);
                }
            }
            let my = y.iter().sum::<f64>() / y.len() as f64;
            starts.push(vec![if my != 0.0 { my } else { 1.0 }, 0.0]);
            best_of(model, x, y, &starts)
        }
        Model::ExpOffset => {
            // Starts: the exponential without offset, and for each sign of a an offset just
            // outside the data range with the log-linear fit of |y - c0| (the offset model
            // has a valley along which a, b, c trade off; several starts avoid a poor one).
            let mut starts = vec![];
            if let Ok(e) = fit_model(Model::Exp, x, y) {
                starts.push(vec![e.a, e.b, 0.0]);
            }
            let ymin = y.iter().cloned().fold(f64::INFINITY, f64::min);
            let ymax = y.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let range = (ymax - ymin).max(f64::EPSILON * ymax.abs().max(1.0));
            for frac in [0.1, 1.0] {
                for sign in [1.0, -1.0] {
                    let c0 = if sign > 0.0 {
                        ymin - frac * range
                    } else {
                        ymax + frac * range
                    };
                    let ly: Vec<f64> = y.iter().map(|v| (sign * (v - c0)).ln()).collect();
                    if let Ok((la, b)) = ols(x, &ly) {
                        starts.push(vec![sign * la.exp(), b, c0]);
                    }
                }
            }
            if let Ok(l) = ols(x, y) {
                // Nearly linear data: a e^(bx) + c with small b; start b from the x range.
                let xr = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                    - x.iter().cloned().fold(f64::INFINITY, f64::min);
                let b0 = 0.1 / xr.max(f64::MIN_POSITIVE);
                starts.push(vec![l.1 / b0, b0, l.0 - l.1 / b0]);
            }
            best_of(model, x, y, &starts)
        }
    }
}

fn best_of(model: Model, x: &[f64], y: &[f64], starts: &[Vec<f64>]) -> Result<RegressionFit> {
    let mut best: Option<(Vec<f64>, f64, usize, bool)> = None;
    for s in starts {
        let r = levenberg_marquardt(model, x, y, s);
        if r.1.is_finite() && best.as_ref().is_none_or(|b| r.1 < b.1) {
            best = Some(r);
        }
    }
    let (p, _, it, conv) = best.ok_or_else(|| StatsError::NoConvergence {
        what: "nonlinear least squares",
        detail: format!("{}: every start overflowed", model.name()),
    })?;
    finish(model, x, y, &p, it, conv)
}

/// Fits every model of [`Model::ALL`]; a model that cannot be fitted (e.g. `power` with
/// x <= 0) gives its error without stopping the others.
pub fn fit_all(x: &[f64], y: &[f64]) -> Vec<(Model, Result<RegressionFit>)> {
    Model::ALL
        .into_iter()
        .map(|m| (m, fit_model(m, x, y)))
        .collect()
}

/// One model fitted to two groups (e.g. grains before and after breakage, paper Fig. 12)
/// and the F test of whether one curve fits both.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupComparison {
    /// The model.
    pub model: Model,
    /// Fit to the first group.
    pub first: RegressionFit,
    /// Fit to the second group.
    pub second: RegressionFit,
    /// Fit to both groups pooled.
    pub pooled: RegressionFit,
    /// F = ((S_pooled - S_1 - S_2) / p) / ((S_1 + S_2) / (n_1 + n_2 - 2p)).
    pub f_statistic: f64,
    /// Numerator degrees of freedom p (number of parameters).
    pub df_num: usize,
    /// Denominator degrees of freedom n_1 + n_2 - 2p.
    pub df_den: usize,
    /// P(F_{p, n1+n2-2p} >= f_statistic): small means the groups need different curves.
    pub p_value: f64,
}

/// Fits `model` to each group and to both pooled, and computes Chow's (1960) F test of
/// equal parameters in the two groups ("Tests of equality between sets of coefficients in
/// two linear regressions", Econometrica 28). Exact for `linear` under normal errors;
/// for the nonlinear models it is the usual asymptotic extra-sum-of-squares F test (Bates &
/// Watts 1988, section 3.10). `exp-loglin` is refused: it does not minimise SS_res on y, so
/// the sums of squares do not compare. Each group needs one more point than parameters.
pub fn compare_two_groups(
    model: Model,
    first: (&[f64], &[f64]),
    second: (&[f64], &[f64]),
) -> Result<GroupComparison> {
    if model == Model::ExpLoglin {
        return Err(StatsError::InvalidParameter {
            name: "comparison model",
            value: model.name().into(),
            reason: "the F test needs a least-squares fit on y; use exp".into(),
        });
    }
    let f1 = fit_model(model, first.0, first.1)?;
    let f2 = fit_model(model, second.0, second.1)?;
    let x: Vec<f64> = first.0.iter().chain(second.0).copied().collect();
    let y: Vec<f64> = first.1.iter().chain(second.1).copied().collect();
    let pooled = fit_model(model, &x, &y)?;
    let k = model.n_params();
    let df_den = x.len() - 2 * k; // >= 2 since each group has >= k + 1 points
    let separate = f1.sse + f2.sse;
    // A nonlinear pooled fit can land a hair above the separate sum; never negative.
    let extra = (pooled.sse - separate).max(0.0);
    let (f_statistic, p_value) = if separate > 0.0 {
        let f = (extra / k as f64) / (separate / df_den as f64);
        let dist =
            statrs::distribution::FisherSnedecor::new(k as f64, df_den as f64).map_err(|e| {
                StatsError::InvalidParameter {
                    name: "F distribution",
                    value: format!("({k}, {df_den})"),
                    reason: e.to_string(),
                }
            })?;
        (f, statrs::distribution::ContinuousCDF::sf(&dist, f))
    } else if extra > 0.0 {
        (f64::INFINITY, 0.0)
    } else {
        (0.0, 1.0)
    };
    Ok(GroupComparison {
        model,
        first: f1,
        second: f2,
        pooled,
        f_statistic,
        df_num: k,
        df_den,
        p_value,
    })
}
