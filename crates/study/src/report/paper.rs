//! "The paper vs this study": every number and trend the paper reports for its simulated
//! population, next to the study's, with the rule that says whether they agree. One
//! definition, used by the report (HTML), `summary.json` and `bench/paper`
//! (docs/paper-reproduction.md), so the three never disagree.
//!
//! Agreement rules (decisions in docs/decisions.md): sigma_0 within +-10 % of 51.38 MPa (the
//! validation half when the study calibrated); m agrees when 3.15 lies inside its interval;
//! primary fragments 2-4 in >= 70 % of grains; the most populated 0.1 mm bin of fragments of
//! at least 0.2 mm lies in 0.2-0.4 mm; a trend agrees when the fitted slope has the paper's
//! sign; R^2 and MSE are reported, not judged (the paper's come from 30-grain scatter).

use super::{escape, rich_html};
use crate::figures::MIN_FRAGMENT_BLOCKS;
use crate::results::{FitRecord, StudyResults, WeibullSummary};
use serde::Serialize;
use std::fmt::Write;

/// The paper's simulated characteristic strength and Weibull modulus (Section 3.3).
pub const PAPER_SIGMA0_MPA: f64 = 51.38;
/// The paper's simulated Weibull modulus (Section 3.3).
pub const PAPER_M: f64 = 3.15;

/// One line of the comparison.
#[derive(Clone, Debug, Serialize)]
pub struct PaperRow {
    /// What is compared.
    pub quantity: String,
    /// The paper's value.
    pub paper: String,
    /// This study's value.
    pub study: String,
    /// `Some(true)` agrees by the module's rule, `Some(false)` does not, `None` not judged.
    pub agrees: Option<bool>,
}

fn row(q: &str, paper: &str, study: String, agrees: Option<bool>) -> PaperRow {
    PaperRow {
        quantity: q.into(),
        paper: paper.into(),
        study,
        agrees,
    }
}

fn fit<'a>(r: &'a StudyResults, relation: &str, model: &str) -> Option<&'a FitRecord> {
    r.fits
        .iter()
        .find(|f| f.relation == relation && f.model == model)
}

/// The slope's sign word of a linear or exponential fit (`b` in a + b x and a e^(b x)).
fn trend(f: Option<&FitRecord>) -> (String, Option<f64>) {
    match f.and_then(|f| f.params.get(1).copied()) {
        Some(b) if b > 0.0 => ("increasing".into(), Some(b)),
        Some(b) if b < 0.0 => ("decreasing".into(), Some(b)),
        Some(b) => ("flat".into(), Some(b)),
        None => ("no fit".into(), None),
    }
}

fn weibull<'a>(r: &'a StudyResults, source: &str) -> Option<&'a WeibullSummary> {
    r.weibull.iter().find(|w| w.source == source)
}

/// The comparison rows for `r`.
pub fn paper_comparison(r: &StudyResults) -> Vec<PaperRow> {
    let mut rows = Vec::new();
    let (w, which) = match weibull(r, "validation half") {
        Some(w) => (Some(w), "validation half"),
        None => (weibull(r, "simulation"), "all crushed grains"),
    };
    match w {
        Some(w) => {
            let s0 = w.sigma0_pa / 1e6;
            rows.push(row(
                &format!("σ₀ (MPa), {which}"),
                "51.38 (simulated; 50.65 measured)",
                format!(
                    "{s0:.2} ({:.1}–{:.1}), {:+.1} %",
                    w.sigma0_ci_pa[0] / 1e6,
                    w.sigma0_ci_pa[1] / 1e6,
                    100.0 * (s0 / PAPER_SIGMA0_MPA - 1.0)
                ),
                Some((s0 / PAPER_SIGMA0_MPA - 1.0).abs() <= 0.10),
            ));
            let inside = w.m_ci[0] <= PAPER_M && PAPER_M <= w.m_ci[1];
            rows.push(row(
                &format!("Weibull m, {which}"),
                "3.15 (simulated; 2.21 measured)",
                format!(
                    "{:.2} ({:.2}–{:.2}), n = {}",
                    w.m, w.m_ci[0], w.m_ci[1], w.n
                ),
                (w.m_ci[0].is_finite() && w.m_ci[1].is_finite()).then_some(inside),
            ));
        }
        None => rows.push(row("σ₀, m", "51.38 MPa, 3.15", "no fit".into(), None)),
    }
    if let Some(c) = &r.calibration {
        rows.push(row(
            "calibration",
            "Table 1 calibrated to the lab's σ₀",
            format!(
                "bond strengths × {:.4} on {} grains ({}), σ₀ {:.2} MPa{}",
                c.calibration.factor,
                c.calibration_labels.len(),
                c.rule,
                c.calibration.achieved_sigma0_pa / 1e6,
                if c.calibration.converged {
                    ""
                } else {
                    ", NOT converged"
                }
            ),
            None,
        ));
    }
    let crushed: Vec<usize> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref().map(|c| c.n_primary_fragments))
        .collect();
    if !crushed.is_empty() {
        let ok = crushed.iter().filter(|n| (2..=4).contains(*n)).count();
        let frac = ok as f64 / crushed.len() as f64;
        rows.push(row(
            "primary fragments 2–4",
            "2–4 per grain",
            format!("{ok} of {} grains ({:.0} %)", crushed.len(), 100.0 * frac),
            Some(frac >= 0.7),
        ));
    }
    let d: Vec<f64> = r
        .grains
        .iter()
        .filter(|g| g.selected)
        .map(|g| g.morphology.d_eq_m * 1e3)
        .collect();
    if !d.is_empty() {
        let lo = d.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = d.iter().copied().fold(0.0, f64::max);
        rows.push(row(
            "grain size d (mm)",
            "1.2–1.8, most 1.4–1.5 (Fig. 11a)",
            format!("{lo:.2}–{hi:.2}, n = {}", d.len()),
            None,
        ));
    }
    // Fig. 11b: fragments of at least 0.2 mm in 0.1 mm bins.
    let frag: Vec<f64> = r
        .fragments
        .iter()
        .filter(|f| f.n_blocks >= MIN_FRAGMENT_BLOCKS)
        .map(|f| f.morphology.d_eq_m * 1e3)
        .filter(|d| *d >= 0.2)
        .collect();
    if !frag.is_empty() {
        let mut bins = std::collections::BTreeMap::<i64, usize>::new();
        for d in &frag {
            *bins.entry((d * 10.0).floor() as i64).or_default() += 1;
        }
        let (mode, n_mode) = bins
            .iter()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(k, n)| (*k, *n))
            .unwrap_or((0, 0));
        let in_range = frag.iter().filter(|d| **d < 0.4).count();
        rows.push(row(
            "fragment size ≥ 0.2 mm (Fig. 11b)",
            "mostly 0.2–0.4 mm",
            format!(
                "most populated bin {:.1}–{:.1} mm ({n_mode}); {in_range} of {} in 0.2–0.4 mm",
                mode as f64 / 10.0,
                (mode + 1) as f64 / 10.0,
                frag.len()
            ),
            Some((2..=3).contains(&mode)),
        ));
    }
    let fits = [
        (
            "fd_vs_d_before",
            "linear",
            "F_D vs d before (Fig. 12a)",
            "decreasing, linear R² = 0.625",
            -1.0,
        ),
        (
            "fd_vs_d_after",
            "exp",
            "F_D vs d after (Fig. 12b)",
            "decreasing, exponential R² = 0.931",
            -1.0,
        ),
        (
            "strength_vs_fd",
            "linear",
            "σ_f vs F_D (Fig. 13)",
            "increasing, linear MSE = 73.091 MPa²",
            1.0,
        ),
        (
            "ei_vs_fd_before",
            "linear",
            "EI vs F_D before (Fig. 14a)",
            "increasing",
            1.0,
        ),
        (
            "fi_vs_fd_before",
            "linear",
            "FI vs F_D before (Fig. 14b)",
            "decreasing",
            -1.0,
        ),
        (
            "si_vs_fd_before",
            "linear",
            "SI vs F_D before (Fig. 14c)",
            "increasing, lowest MSE of the three",
            1.0,
        ),
        (
            "ei_vs_fd_after",
            "linear",
            "EI vs F_D after (Fig. 15a)",
            "decreasing",
            -1.0,
        ),
        (
            "fi_vs_fd_after",
            "linear",
            "FI vs F_D after (Fig. 15b)",
            "increasing",
            1.0,
        ),
        (
            "si_vs_fd_after",
            "linear",
            "SI vs F_D after (Fig. 15c)",
            "decreasing",
            -1.0,
        ),
    ];
    for (relation, model, q, paper, sign) in fits {
        let f = fit(r, relation, model);
        let (word, b) = trend(f);
        let study = match f {
            Some(f) => format!(
                "{word}, {model} R² = {:.3}, MSE = {:.4}, n = {}",
                f.r2, f.mse, f.n
            ),
            None => "no fit".into(),
        };
        rows.push(row(q, paper, study, b.map(|b| b * sign > 0.0)));
    }
    if let Some(lin) = fit(r, "fd_vs_d_after", "linear") {
        if let Some(exp) = fit(r, "fd_vs_d_after", "exp") {
            rows.push(row(
                "F_D vs d after: exponential better than linear",
                "yes (R² 0.931)",
                format!("exp R² {:.3} vs linear {:.3}", exp.r2, lin.r2),
                Some(exp.r2 > lin.r2),
            ));
        }
    }
    rows
}

/// The report section: the comparison table, and the calibration when there was one.
pub fn section(r: &StudyResults) -> String {
    let rows = paper_comparison(r);
    let mut h = String::from(
        "<h2 id=\"paper\">The paper vs this study</h2>\n<table><tr><th>quantity</th>\
         <th>paper</th><th>this study</th><th>agrees</th></tr>\n",
    );
    for x in &rows {
        let a = match x.agrees {
            Some(true) => "yes",
            Some(false) => "no",
            None => "—",
        };
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td{}>{a}</td></tr>",
            rich_html(&x.quantity),
            rich_html(&x.paper),
            rich_html(&x.study),
            if x.agrees == Some(false) {
                " class=\"warn\""
            } else {
                ""
            }
        );
    }
    h.push_str(
        "</table>\n<p class=\"note\">Rules: σ<sub>0</sub> within ±10 % of 51.38 MPa; m agrees \
         when 3.15 lies inside its interval; primary fragments 2–4 in at least 70 % of grains; \
         the most populated 0.1 mm bin of fragments ≥ 0.2 mm in 0.2–0.4 mm; a trend agrees when \
         the fitted slope has the paper's sign. R² and MSE are shown, not judged.</p>\n",
    );
    if let Some(c) = &r.calibration {
        let cal = &c.calibration;
        let _ = write!(
            h,
            "<h3>Calibration</h3>\n<p>Bond strengths scaled by <b>{:.4}</b> (tensile {:.3} MPa, \
             cohesion {:.3} MPa) on {} calibration grains (size ranks `{}`), target σ<sub>0</sub> \
             = {:.2} MPa, {}; {} validation grains crushed with the same strengths.</p>\n\
             <table><tr><th>round</th><th>factor</th><th>σ<sub>0</sub> (MPa)</th><th>m</th>\
             <th>n</th><th>failed</th></tr>\n",
            cal.factor,
            cal.bond_tensile_strength_pa / 1e6,
            cal.bond_cohesion_pa / 1e6,
            c.calibration_labels.len(),
            escape(&c.rule),
            cal.target_sigma0_pa / 1e6,
            if cal.converged {
                "converged"
            } else {
                "<b>not converged</b> (best round kept)"
            },
            c.validation_labels.len()
        );
        for (i, x) in cal.rounds.iter().enumerate() {
            let _ = writeln!(
                h,
                "<tr><td class=\"num\">{}</td><td class=\"num\">{:.4}</td><td class=\"num\">{:.2}</td>\
                 <td class=\"num\">{:.2}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                i + 1,
                x.factor,
                x.sigma0_pa / 1e6,
                x.m,
                x.n,
                x.n_failed
            );
        }
        h.push_str("</table>\n");
    }
    h
}
