//! Crushing strength figure (paper Figs. 8 and 9a): (a) the Jaeger strength of every grain or
//! test, with each data set's characteristic stress sigma_0 as a dashed line; (b) the survival
//! probability of each data set with its fitted Weibull curve P_s = exp(-(sigma/sigma_0)^m),
//! simulation and laboratory together when both exist.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::canvas::{self, cell, fit_withheld, pe, series_colour, Plot, Table, MIN_FIT_POINTS};
use super::text::{self, font, sig};
use super::{Planned, StudyFigureError};
use crate::results::{StudyResults, WeibullSummary};

/// One data set in plot units (MPa).
pub(crate) struct StrengthSet {
    pub source: String,
    /// (grain or test number from 1, strength MPa).
    pub per_grain: Vec<(f64, f64)>,
    /// (strength MPa, survival probability), sorted by strength.
    pub survival: Vec<(f64, f64)>,
    pub estimator: String,
    /// (m, sigma_0 MPa, m CI, sigma_0 CI MPa) when fitted on at least
    /// [`MIN_FIT_POINTS`] strengths.
    pub fit: Option<(f64, f64, [f64; 2], [f64; 2])>,
    /// n of a fit left undrawn (with its sigma_0 line) because n < [`MIN_FIT_POINTS`].
    pub withheld: Option<usize>,
}

pub struct StrengthPlot {
    pub(crate) sets: Vec<StrengthSet>,
    /// Shown in a band under both panels: fits not drawn.
    pub(crate) warnings: Vec<String>,
}

/// Dash (length, gap) in pixels of the sigma_0 lines, in the plot and in their legend swatch.
const S0_DASH: (i32, i32) = (14, 8);

fn ci_text(ci: [f64; 2], digits: usize) -> String {
    if ci.iter().all(|v| v.is_finite()) {
        format!(" [{}, {}]", sig(ci[0], digits), sig(ci[1], digits))
    } else {
        String::new()
    }
}

impl StrengthPlot {
    /// Panel (b) is drawn when some data set has survival probabilities, fitted or not.
    fn two_panels(&self) -> bool {
        self.sets.iter().any(|s| !s.survival.is_empty())
    }
}

impl Plot for StrengthPlot {
    fn size(&self) -> (u32, u32) {
        let h = canvas::PANEL_H + 60 + text::warning_band_px(self.warnings.len());
        if self.two_panels() {
            (2 * canvas::PANEL_W, h)
        } else {
            (canvas::PANEL_W, h)
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = text::warning_band(
            root,
            &self.warnings,
            text::warning_band_px(self.warnings.len()),
        )?;
        let two = self.two_panels();
        let (left, right) = if two {
            let (l, r) = root.split_horizontally(canvas::PANEL_W);
            (l, Some(r))
        } else {
            (root.clone(), None)
        };
        self.draw_per_grain(&text::titled(&left, "(a) crushing strength per grain")?)?;
        if let Some(r) = right {
            self.draw_survival(&text::titled(&r, "(b) probability of survival")?)?;
        }
        Ok(())
    }

    /// Rows `strength` (panel a: grain / test number and strength) and `survival` (panel b:
    /// strength and probability of survival) of every data set. The fitted curves are not
    /// repeated: their parameters are in the study results and the caption.
    fn table(&self) -> Table {
        let mut t = Table::new(&["source", "kind", "number", "sigma_f_mpa", "p_s"]);
        for s in &self.sets {
            for (k, v) in &s.per_grain {
                t.rows.push(vec![
                    s.source.clone(),
                    "strength".into(),
                    format!("{}", *k as u64),
                    cell(*v),
                    String::new(),
                ]);
            }
            for (v, p) in &s.survival {
                t.rows.push(vec![
                    s.source.clone(),
                    "survival".into(),
                    String::new(),
                    cell(*v),
                    cell(*p),
                ]);
            }
        }
        t
    }
}

/// Axis titles with `_{...}` subscripts (see `text::draw_rich_text`).
const STRENGTH_TITLE: &str = "Crushing strength σ_{f} (MPa)";
const SURVIVAL_TITLE: &str = "Probability of survival P_{s}";
const X_AREA: u32 = 80;
const Y_AREA: u32 = 100;

impl StrengthPlot {
    fn draw_per_grain<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        let n_max = self
            .sets
            .iter()
            .map(|s| s.per_grain.len())
            .max()
            .unwrap_or(1) as f64;
        let yr = canvas::from_zero_range(
            self.sets
                .iter()
                .flat_map(|s| s.per_grain.iter().map(|p| p.1))
                .chain(self.sets.iter().filter_map(|s| s.fit.map(|f| f.1))),
        );
        // Headroom for the legend above the points.
        let yr = yr.start..(yr.end * 1.3);
        let mut chart = ChartBuilder::on(area)
            .margin(24)
            .x_label_area_size(X_AREA)
            .y_label_area_size(Y_AREA)
            .build_cartesian_2d(0.0..(n_max + 1.0), yr)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .label_style(font(canvas::TICK_PX))
            .x_label_formatter(&text::tick)
            .y_label_formatter(&text::tick)
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(pe)?;
        text::axis_titles(
            area,
            chart.plotting_area().get_pixel_range(),
            "Grain / test number",
            X_AREA,
            STRENGTH_TITLE,
            Y_AREA,
        )?;
        for (i, s) in self.sets.iter().enumerate() {
            let col = series_colour(i);
            chart
                .draw_series(s.per_grain.iter().map(|p| marker(i, *p, col)))
                .map_err(pe)?
                .label(format!("{} (n = {})", s.source, s.per_grain.len()))
                .legend(move |(x, y)| marker(i, (x + 18, y), col));
            if let Some((_, s0, _, _)) = s.fit {
                let (dash, gap) = S0_DASH;
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(0.0, s0), (n_max + 1.0, s0)],
                        dash,
                        gap,
                        col.stroke_width(2),
                    ))
                    .map_err(pe)?
                    .label(format!("{} σ₀ = {} MPa", s.source, sig(s0, 4)))
                    .legend(move |(x, y)| {
                        DashedPathElement::new(
                            vec![(x, y), (x + 36, y)],
                            dash,
                            gap,
                            col.stroke_width(2),
                        )
                    });
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)
    }

    fn draw_survival<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        let xr = canvas::from_zero_range(
            self.sets
                .iter()
                .flat_map(|s| s.survival.iter().map(|p| p.0)),
        );
        let xr = xr.start..(xr.end * 1.1);
        let mut chart = ChartBuilder::on(area)
            .margin(24)
            .x_label_area_size(X_AREA)
            .y_label_area_size(Y_AREA)
            .build_cartesian_2d(xr.clone(), 0.0..1.05)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .label_style(font(canvas::TICK_PX))
            .x_label_formatter(&text::tick)
            .y_label_formatter(&text::tick)
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(pe)?;
        text::axis_titles(
            area,
            chart.plotting_area().get_pixel_range(),
            STRENGTH_TITLE,
            X_AREA,
            SURVIVAL_TITLE,
            Y_AREA,
        )?;
        for (i, s) in self.sets.iter().enumerate() {
            let col = series_colour(i);
            if s.survival.is_empty() {
                continue;
            }
            chart
                .draw_series(s.survival.iter().map(|p| marker(i, *p, col)))
                .map_err(pe)?
                .label(format!("{} ({} estimator)", s.source, s.estimator))
                .legend(move |(x, y)| marker(i, (x + 18, y), col));
            if let Some((m, s0, m_ci, s0_ci)) = s.fit {
                let n = 300;
                let step = (xr.end - xr.start) / n as f64;
                let pts = (0..=n).map(|k| {
                    let x = xr.start + step * k as f64;
                    (x, grainbreak_stats::weibull_survival(x, m, s0))
                });
                chart
                    .draw_series(LineSeries::new(pts, col.stroke_width(canvas::LINE_W)))
                    .map_err(pe)?
                    .label(format!(
                        "Weibull: m = {}{}, σ₀ = {}{} MPa",
                        sig(m, 3),
                        ci_text(m_ci, 3),
                        sig(s0, 4),
                        ci_text(s0_ci, 4)
                    ))
                    .legend(move |(x, y)| {
                        PathElement::new(
                            vec![(x, y), (x + 36, y)],
                            col.stroke_width(canvas::LINE_W),
                        )
                    });
            }
        }
        // The survival curve falls from upper left to lower right: lower left stays empty.
        legend(&mut chart, SeriesLabelPosition::LowerLeft)
    }
}

/// Data set i's marker: circles for the first (simulation), triangles for the second (lab),
/// then squares, so the sets differ in shape as well as colour (print in grey).
fn marker<DB: DrawingBackend, C: Clone + 'static>(
    i: usize,
    p: C,
    col: RGBColor,
) -> DynElement<'static, DB, C> {
    match i % 3 {
        0 => Circle::new(p, 8, col.filled()).into_dyn(),
        1 => TriangleMarker::new(p, 10, col.filled()).into_dyn(),
        _ => Cross::new(p, 8, col.stroke_width(3)).into_dyn(),
    }
}

fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(pos)
        .margin(16)
        .legend_area_size(50)
        .label_font(font(canvas::LEGEND_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(150, 150, 150))
        .draw()
        .map_err(pe)
}

/// The summary's fit in MPa when its parameters are usable (whatever its n).
fn summary_fit(w: &WeibullSummary) -> Option<(f64, f64, [f64; 2], [f64; 2])> {
    (w.m.is_finite() && w.m > 0.0 && w.sigma0_pa.is_finite() && w.sigma0_pa > 0.0).then(|| {
        (
            w.m,
            w.sigma0_pa / 1e6,
            w.m_ci,
            [w.sigma0_ci_pa[0] / 1e6, w.sigma0_ci_pa[1] / 1e6],
        )
    })
}

/// Figs. 8 / 9a. Data sets: one per Weibull summary (simulation first, then lab and any
/// other source, in the order stored); the simulation's per-grain strengths come from the
/// crushed grains in label order, the others' from the summary as stored. When there is no
/// Weibull summary but grains were crushed, only panel (a) is drawn. Skipped when no strength
/// exists at all.
pub fn strength_figure(
    r: &StudyResults,
) -> Result<Option<Planned<StrengthPlot>>, StudyFigureError> {
    const ID: &str = "fig08_strength_survival";
    let mut crushed: Vec<(u32, f64)> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref().map(|c| (g.label, c.sigma_f_pa)))
        .collect();
    crushed.sort_by_key(|c| c.0);
    let (grain_pts, dropped) = canvas::finite_points(
        crushed
            .iter()
            .enumerate()
            .map(|(i, c)| ((i + 1) as f64, c.1 / 1e6)),
    );
    let mut sets = Vec::new();
    let mut order: Vec<&WeibullSummary> = r.weibull.iter().collect();
    // Stable: simulation first, then the rest as stored.
    order.sort_by_key(|w| w.source != "simulation");
    for w in order {
        if w.strengths_pa.len() != w.survival.len() {
            return Err(StudyFigureError::Data {
                figure: ID.into(),
                reason: format!(
                    "Weibull summary '{}' has {} strengths but {} survival probabilities",
                    w.source,
                    w.strengths_pa.len(),
                    w.survival.len()
                ),
            });
        }
        let (survival, _) = canvas::finite_points(
            w.strengths_pa
                .iter()
                .zip(&w.survival)
                .map(|(s, p)| (s / 1e6, *p)),
        );
        let per_grain = if w.source == "simulation" && !grain_pts.is_empty() {
            grain_pts.clone()
        } else {
            canvas::finite_points(
                w.strengths_pa
                    .iter()
                    .enumerate()
                    .map(|(i, s)| ((i + 1) as f64, s / 1e6)),
            )
            .0
        };
        let fit = summary_fit(w);
        let few = w.n < MIN_FIT_POINTS;
        sets.push(StrengthSet {
            source: w.source.clone(),
            per_grain,
            survival,
            estimator: w.estimator.clone(),
            fit: fit.filter(|_| !few),
            withheld: (fit.is_some() && few).then_some(w.n),
        });
    }
    if !sets.iter().any(|s| s.source == "simulation") && !grain_pts.is_empty() {
        sets.insert(
            0,
            StrengthSet {
                source: "simulation".into(),
                per_grain: grain_pts.clone(),
                survival: vec![],
                estimator: String::new(),
                fit: None,
                withheld: None,
            },
        );
    }
    if sets.iter().all(|s| s.per_grain.is_empty()) {
        return Ok(None);
    }
    let mut caption = String::from(
        "(a) Jaeger crushing strength σ_f = F_f / d² of each grain (simulation: crushed grains in label \
         order) or test (other data sets: as stored), with each data set's characteristic stress σ₀ \
         (dashed).",
    );
    let fitted: Vec<String> = sets
        .iter()
        .filter_map(|s| {
            s.fit.map(|(m, s0, m_ci, s0_ci)| {
                format!(
                    "{}: m = {}{}, σ₀ = {}{} MPa (n = {})",
                    s.source,
                    sig(m, 3),
                    ci_text(m_ci, 3),
                    sig(s0, 4),
                    ci_text(s0_ci, 4),
                    s.survival.len()
                )
            })
        })
        .collect();
    let withheld: Vec<(String, usize)> = sets
        .iter()
        .filter_map(|s| s.withheld.map(|n| (s.source.clone(), n)))
        .collect();
    let two = sets.iter().any(|s| !s.survival.is_empty());
    if fitted.is_empty() && !two {
        caption.push_str(" No Weibull fit was available, so panel (b) is not drawn.");
    } else if fitted.is_empty() {
        caption.push_str(" (b) Probability of survival of each strength (estimator as named); no Weibull curve is drawn.");
    } else {
        let methods: Vec<String> = r
            .weibull
            .iter()
            .map(|w| format!("{} by {}", w.source, w.method))
            .collect();
        caption.push_str(&format!(
            " (b) Probability of survival of each strength (points, estimator as named) and the fitted \
             Weibull curve P_s = exp(−(σ/σ₀)^m) (lines; fitted {}). {}. Brackets: confidence intervals \
             (paper Figs. 8 and 9a).",
            methods.join(", "),
            fitted.join("; ")
        ));
    }
    for (source, n) in &withheld {
        caption.push_str(&format!(
            " The {source} Weibull fit and its σ₀ are not drawn: n = {n} < {MIN_FIT_POINTS} strengths."
        ));
    }
    caption.push_str(&super::dropped_note(dropped));
    let warnings = withheld
        .iter()
        .map(|(source, n)| fit_withheld(&format!("{source} Weibull"), *n))
        .collect();
    Ok(Some(Planned {
        id: ID,
        title: "Crushing strength and probability of survival".into(),
        caption,
        plot: StrengthPlot { sets, warnings },
    }))
}
