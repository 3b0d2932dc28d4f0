//! Scatter figures of the paper's section 4 with the runner's regressions drawn over them:
//! F_D against size before and after breakage (Fig. 12), crushing strength against F_D
//! (Fig. 13), and the shape indexes EI, FI, SI against F_D before (Fig. 14) and after
//! (Fig. 15) breakage. Fits come from `StudyResults::fits` by relation name (`fd_vs_d_before`,
//! `strength_vs_fd`, `ei_vs_fd_after`, ...) and are evaluated in their own units (from their
//! column names), so they are drawn correctly on the mm / MPa axes.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::canvas::{
    self, cell, column_to_si, fit_curve, fit_withheld, pe, series_colour, Plot, Table,
    MIN_FIT_POINTS,
};
use super::text::{self, font, sig};
use super::{dropped_note, fragments_after, grains_before, Planned};
use crate::results::{FitRecord, Morphology, StudyResults};

/// A fitted curve ready to draw.
pub(crate) struct FitLine {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// Which particle a point is: a grain by label, or fragment `fragment` of grain `grain`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct PointId {
    pub grain: u32,
    pub fragment: Option<usize>,
}

/// One scatter panel in plot units.
pub struct ScatterPanel {
    pub(crate) title: String,
    /// Axis titles, with `_{...}` subscripts (see `text::draw_rich_text`).
    pub(crate) x_label: String,
    pub(crate) y_label: String,
    pub(crate) points_label: String,
    pub(crate) points: Vec<(f64, f64)>,
    /// The particle of each point, in the order of `points`.
    pub(crate) ids: Vec<PointId>,
    /// CSV: the particle set ("before", "after", "crushed") and the x and y column names.
    pub(crate) set: &'static str,
    pub(crate) x_col: &'static str,
    pub(crate) y_col: &'static str,
    pub(crate) colour: RGBColor,
    pub(crate) fits: Vec<FitLine>,
    /// Shown under the panel: fits not drawn (see `canvas::MIN_FIT_POINTS`).
    pub(crate) warnings: Vec<String>,
}

pub struct ScatterPlot {
    pub(crate) panels: Vec<ScatterPanel>,
}

impl ScatterPlot {
    /// One band height for every panel, so that their axes line up.
    fn band_px(&self) -> u32 {
        text::warning_band_px(
            self.panels
                .iter()
                .map(|p| p.warnings.len())
                .max()
                .unwrap_or(0),
        )
    }
}

impl Plot for ScatterPlot {
    fn size(&self) -> (u32, u32) {
        let titled = self.panels.iter().any(|p| !p.title.is_empty());
        (
            self.panels.len() as u32 * canvas::PANEL_W,
            canvas::PANEL_H + if titled { 60 } else { 0 } + self.band_px(),
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let areas = root.split_evenly((1, self.panels.len()));
        let band = self.band_px();
        for (p, a) in self.panels.iter().zip(&areas) {
            let a = text::titled(a, &p.title)?;
            draw_scatter(&text::warning_band(&a, &p.warnings, band)?, p)?;
        }
        Ok(())
    }

    /// One row per particle and set: the panels of one set share their particles and x
    /// column (Figs. 14, 15: F_D with EI, FI and SI), so their y values go into one row; a
    /// value not plotted (not finite) is left empty. The `set` column appears only when the
    /// figure shows several sets, the `fragment` column only when it shows fragments.
    fn table(&self) -> Table {
        let mut sets: Vec<&str> = Vec::new();
        let mut cols: Vec<&str> = Vec::new();
        for p in &self.panels {
            if !sets.contains(&p.set) {
                sets.push(p.set);
            }
            for c in [p.x_col, p.y_col] {
                if !cols.contains(&c) {
                    cols.push(c);
                }
            }
        }
        let with_set = sets.len() > 1;
        let with_fragment = self
            .panels
            .iter()
            .any(|p| p.ids.iter().any(|i| i.fragment.is_some()));
        let mut header: Vec<&str> = Vec::new();
        if with_set {
            header.push("set");
        }
        header.push("grain");
        if with_fragment {
            header.push("fragment");
        }
        header.extend(&cols);
        let mut t = Table::new(&header);
        let mut row_of = std::collections::HashMap::new();
        let mut values: Vec<Vec<f64>> = Vec::new();
        let mut keys = Vec::new();
        for p in &self.panels {
            let (cx, cy) = (
                cols.iter().position(|c| *c == p.x_col).unwrap_or(0),
                cols.iter().position(|c| *c == p.y_col).unwrap_or(0),
            );
            for (id, q) in p.ids.iter().zip(&p.points) {
                let r = *row_of.entry((p.set, *id)).or_insert_with(|| {
                    keys.push((p.set, *id));
                    values.push(vec![f64::NAN; cols.len()]);
                    values.len() - 1
                });
                values[r][cx] = q.0;
                values[r][cy] = q.1;
            }
        }
        for ((set, id), v) in keys.iter().zip(&values) {
            let mut row = Vec::with_capacity(header.len());
            if with_set {
                row.push(set.to_string());
            }
            row.push(id.grain.to_string());
            if with_fragment {
                row.push(id.fragment.map(|f| f.to_string()).unwrap_or_default());
            }
            row.extend(v.iter().map(|x| cell(*x)));
            t.rows.push(row);
        }
        t
    }
}

/// Dash (length, gap) in pixels of the i-th fit line, `None` for solid: competing fits often
/// lie on top of each other, so they differ in pattern as well as colour. The legend draws
/// its swatch with the same pattern.
const FIT_DASHES: [Option<(i32, i32)>; 3] = [None, Some((16, 10)), Some((5, 9))];

/// Radius of the point markers, in the plot and in the legend.
const POINT_R: i32 = 7;

/// A point marker at data or legend coordinates.
fn dot<C>(at: C, col: RGBColor) -> Circle<C, i32> {
    Circle::new(at, POINT_R, col.mix(0.8).filled())
}

/// The corner whose box (45 % x 35 % of the axes) holds the fewest points and curve samples:
/// where the legend hides the least data.
fn emptiest_corner(
    pts: impl Iterator<Item = (f64, f64)>,
    xr: &std::ops::Range<f64>,
    yr: &std::ops::Range<f64>,
) -> SeriesLabelPosition {
    let mut counts = [0usize; 4]; // UL, UR, LL, LR
    for (x, y) in pts {
        let u = (x - xr.start) / (xr.end - xr.start);
        let v = (y - yr.start) / (yr.end - yr.start);
        let left = u < 0.45;
        let right = u > 0.55;
        let top = v > 0.65;
        let bottom = v < 0.35;
        if top && left {
            counts[0] += 1;
        }
        if top && right {
            counts[1] += 1;
        }
        if bottom && left {
            counts[2] += 1;
        }
        if bottom && right {
            counts[3] += 1;
        }
    }
    let best = (0..4).min_by_key(|&i| (counts[i], i)).unwrap_or(0);
    [
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::LowerLeft,
        SeriesLabelPosition::LowerRight,
    ][best]
        .clone()
}

fn draw_scatter<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &ScatterPanel,
) -> Result<(), String> {
    let all = || {
        p.points
            .iter()
            .copied()
            .chain(p.fits.iter().flat_map(|f| f.points.iter().copied()))
    };
    let xr = canvas::padded_range(p.points.iter().map(|q| q.0));
    let yr = canvas::padded_range(all().map(|q| q.1));
    // Headroom so that the legend has a free band whichever corner it takes.
    let h = yr.end - yr.start;
    let yr = (yr.start - 0.12 * h)..(yr.end + 0.28 * h);
    const X_AREA: u32 = 80;
    const Y_AREA: u32 = 110;
    let mut chart = ChartBuilder::on(area)
        .margin(24)
        .x_label_area_size(X_AREA)
        .y_label_area_size(Y_AREA)
        .build_cartesian_2d(xr.clone(), yr.clone())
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
        &p.x_label,
        X_AREA,
        &p.y_label,
        Y_AREA,
    )?;
    let col = p.colour;
    chart
        .draw_series(p.points.iter().map(|q| dot(*q, col)))
        .map_err(pe)?
        .label(p.points_label.clone())
        .legend(move |(x, y)| dot((x + 18, y), col));
    for (i, f) in p.fits.iter().enumerate() {
        // Fit colours skip the two used for points (before / after).
        let style = series_colour(i + 2).stroke_width(canvas::LINE_W);
        let pts = f.points.iter().copied();
        match FIT_DASHES[i % FIT_DASHES.len()] {
            None => chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(pe)?
                .label(f.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 36, y)], style)),
            Some((dash, gap)) => chart
                .draw_series(DashedLineSeries::new(pts, dash, gap, style))
                .map_err(pe)?
                .label(f.label.clone())
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 36, y)], dash, gap, style)
                }),
        };
    }
    chart
        .configure_series_labels()
        .position(emptiest_corner(all(), &xr, &yr))
        .margin(16)
        .legend_area_size(50)
        .label_font(font(canvas::LEGEND_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(150, 150, 150))
        .draw()
        .map_err(pe)?;
    Ok(())
}

/// An axis: its title (with `_{...}` subscripts), CSV column name, SI factor and unit name
/// (for MSE), and how to read it from a record.
#[derive(Clone, Copy)]
struct Axis {
    label: &'static str,
    column: &'static str,
    to_si: f64,
    unit: &'static str,
    get: fn(&Morphology) -> f64,
}

const D_MM: Axis = Axis {
    label: "Particle size d (mm)",
    column: "d_mm",
    to_si: 1e-3,
    unit: "mm",
    get: |m| m.d_eq_m * 1e3,
};
const FD: Axis = Axis {
    label: "3D fractal dimension F_{D}",
    column: "fd",
    to_si: 1.0,
    unit: "",
    get: |m| m.fd,
};
const EI: Axis = Axis {
    label: "Elongation index EI = b/a",
    column: "ei",
    to_si: 1.0,
    unit: "",
    get: |m| m.ei,
};
const FI: Axis = Axis {
    label: "Flatness index FI = c/b",
    column: "fi",
    to_si: 1.0,
    unit: "",
    get: |m| m.fi,
};
const SI: Axis = Axis {
    label: "Sphericity index SI",
    column: "si",
    to_si: 1.0,
    unit: "",
    get: |m| m.si,
};

/// Title and CSV column of the crushing-strength axis (MPa).
const STRENGTH_LABEL: &str = "Crushing strength σ_{f} (MPa)";
const STRENGTH_COLUMN: &str = "sigma_f_mpa";

/// The fits of `relation` worth drawing, as lines over the x range of `points`; caption
/// fragments; and the in-figure warnings for fits of fewer than [`MIN_FIT_POINTS`] points,
/// which are not drawn (one line per distinct n: "Warning: linear, exp fit not drawn: n = 3
/// < 5").
struct Fits {
    lines: Vec<FitLine>,
    notes: Vec<String>,
    warnings: Vec<String>,
}

fn fits_for(
    r: &StudyResults,
    relation: &str,
    points: &[(f64, f64)],
    x_to_si: f64,
    y_to_si: f64,
    y_unit: &str,
) -> Fits {
    let mut out = Fits {
        lines: Vec::new(),
        notes: Vec::new(),
        warnings: Vec::new(),
    };
    if points.is_empty() {
        return out;
    }
    let lo = points.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    if hi <= lo {
        return out;
    }
    let fits: Vec<&FitRecord> = r.fits.iter().filter(|f| f.relation == relation).collect();
    // Models withheld for too few points, grouped by n (fits of one relation share their n).
    let mut withheld: Vec<(usize, Vec<&str>)> = Vec::new();
    for f in fits {
        if f.n < MIN_FIT_POINTS {
            match withheld.iter_mut().find(|w| w.0 == f.n) {
                Some(w) => w.1.push(&f.model),
                None => withheld.push((f.n, vec![&f.model])),
            }
            continue;
        }
        // MSE is in the fit's y unit squared; express it in the axis unit.
        let fy = column_to_si(&f.y) / y_to_si;
        let mse = f.mse * fy * fy;
        let mse_unit = if y_unit.is_empty() {
            String::new()
        } else {
            format!(" {y_unit}²")
        };
        let text = format!(
            "{}: R² = {}, MSE = {}{}",
            f.model,
            sig(f.r2, 3),
            sig(mse, 3),
            mse_unit
        );
        match fit_curve(f, x_to_si, y_to_si, lo..hi, 200) {
            Some(points) => {
                out.notes.push(format!("{text} (n = {})", f.n));
                out.lines.push(FitLine {
                    label: text,
                    points,
                });
            }
            None => out.notes.push(format!(
                "{} fit not drawn (unknown model or bad parameters {:?})",
                f.model, f.params
            )),
        }
    }
    for (n, models) in withheld {
        let what = models.join(", ");
        out.notes.push(format!(
            "{what} fit not drawn: n = {n} < {MIN_FIT_POINTS} points"
        ));
        out.warnings.push(fit_withheld(&what, n));
    }
    out
}

/// The finite points of `recs` on axes `x`, `y` with their particles, and how many were not
/// finite.
fn points_of(
    recs: &[(PointId, &Morphology)],
    x: Axis,
    y: Axis,
) -> (Vec<(f64, f64)>, Vec<PointId>, usize) {
    let (mut points, mut ids, mut dropped) = (Vec::new(), Vec::new(), 0);
    for (id, m) in recs {
        let q = ((x.get)(m), (y.get)(m));
        if q.0.is_finite() && q.1.is_finite() {
            points.push(q);
            ids.push(*id);
        } else {
            dropped += 1;
        }
    }
    (points, ids, dropped)
}

#[allow(clippy::too_many_arguments)]
fn panel(
    r: &StudyResults,
    title: &str,
    recs: &[(PointId, &Morphology)],
    set: &'static str,
    x: Axis,
    y: Axis,
    relation: &str,
    points_label: &str,
    colour: RGBColor,
) -> (ScatterPanel, Vec<String>, usize) {
    let (points, ids, dropped) = points_of(recs, x, y);
    let fits = fits_for(r, relation, &points, x.to_si, y.to_si, y.unit);
    (
        ScatterPanel {
            title: title.into(),
            x_label: x.label.into(),
            y_label: y.label.into(),
            points_label: format!("{points_label} (n = {})", points.len()),
            points,
            ids,
            set,
            x_col: x.column,
            y_col: y.column,
            colour,
            fits: fits.lines,
            warnings: fits.warnings,
        },
        fits.notes,
        dropped,
    )
}

/// The grains selected for crushing and the fragments counted after breakage, with their ids.
fn before_recs(r: &StudyResults) -> Vec<(PointId, &Morphology)> {
    grains_before(r)
        .into_iter()
        .map(|g| {
            (
                PointId {
                    grain: g.label,
                    fragment: None,
                },
                &g.morphology,
            )
        })
        .collect()
}

fn after_recs(r: &StudyResults) -> Vec<(PointId, &Morphology)> {
    fragments_after(r)
        .into_iter()
        .map(|f| {
            (
                PointId {
                    grain: f.parent_label,
                    fragment: Some(f.fragment_id),
                },
                &f.morphology,
            )
        })
        .collect()
}

fn fits_sentence(notes: &[String]) -> String {
    if notes.is_empty() {
        "no fit".into()
    } else {
        notes.join("; ")
    }
}

/// Fig. 12: F_D against d, (a) the grains selected for crushing, (b) the fragments of at least
/// [`super::MIN_FRAGMENT_BLOCKS`] blocks, each with its fits (`fd_vs_d_before`,
/// `fd_vs_d_after`). Panels without points are left out; skipped when neither has any.
pub fn fd_vs_size_figure(r: &StudyResults) -> Option<Planned<ScatterPlot>> {
    let before = before_recs(r);
    let after = after_recs(r);
    let mut panels = Vec::new();
    let mut parts = Vec::new();
    let mut dropped = 0;
    for (recs, set, rel, what, name, col) in [
        (
            &before,
            "before",
            "fd_vs_d_before",
            "before breakage",
            "grains",
            canvas::PALETTE[0],
        ),
        (
            &after,
            "after",
            "fd_vs_d_after",
            "after breakage",
            "fragments",
            canvas::PALETTE[1],
        ),
    ] {
        if recs.is_empty() {
            continue;
        }
        let letter = (b'a' + panels.len() as u8) as char;
        let (p, notes, d) = panel(
            r,
            &format!("({letter}) {what}"),
            recs,
            set,
            D_MM,
            FD,
            rel,
            name,
            col,
        );
        if p.points.is_empty() {
            dropped += d;
            continue;
        }
        dropped += d;
        parts.push(format!(
            "({letter}) {what}, {} {name}: {}",
            p.points.len(),
            fits_sentence(&notes)
        ));
        panels.push(p);
    }
    if panels.is_empty() {
        return None;
    }
    Some(Planned {
        id: "fig12_fd_vs_size",
        title: "3D fractal dimension against particle size before and after breakage".into(),
        caption: format!(
            "Box-counting fractal dimension F_D against the volume-equivalent size d, with the fitted \
             regressions (R² and MSE on the original scale). {}. The paper reports a linear relation \
             before breakage (R² = 0.625) and an exponential one after (R² = 0.931) (paper Fig. 12).{}",
            parts.join("; "),
            dropped_note(dropped)
        ),
        plot: ScatterPlot { panels },
    })
}

/// Fig. 13: crushing strength sigma_f (MPa) of each crushed grain against its F_D, with the
/// `strength_vs_fd` fits. Skipped when no grain was crushed.
pub fn strength_vs_fd_figure(r: &StudyResults) -> Option<Planned<ScatterPlot>> {
    let (mut points, mut ids, mut dropped) = (Vec::new(), Vec::new(), 0);
    for g in &r.grains {
        let Some(c) = &g.crush else { continue };
        let q = (g.morphology.fd, c.sigma_f_pa / 1e6);
        if q.0.is_finite() && q.1.is_finite() {
            points.push(q);
            ids.push(PointId {
                grain: g.label,
                fragment: None,
            });
        } else {
            dropped += 1;
        }
    }
    if points.is_empty() {
        return None;
    }
    let fits = fits_for(r, "strength_vs_fd", &points, 1.0, 1e6, "MPa");
    let notes = fits.notes;
    let n = points.len();
    Some(Planned {
        id: "fig13_strength_vs_fd",
        title: "Crushing strength against 3D fractal dimension".into(),
        caption: format!(
            "Jaeger crushing strength σ_f = F_f / d² of the {n} crushed grains against their F_D before \
             breakage, with the fitted regressions: {}. The paper fits a straight line with \
             MSE = 73.091 MPa² (paper Fig. 13).{}",
            fits_sentence(&notes),
            dropped_note(dropped)
        ),
        plot: ScatterPlot {
            panels: vec![ScatterPanel {
                title: String::new(),
                x_label: FD.label.into(),
                y_label: STRENGTH_LABEL.into(),
                points_label: format!("crushed grains (n = {n})"),
                points,
                ids,
                set: "crushed",
                x_col: FD.column,
                y_col: STRENGTH_COLUMN,
                colour: canvas::PALETTE[0],
                fits: fits.lines,
                warnings: fits.warnings,
            }],
        },
    })
}

/// Figs. 14 (`after = false`: grains selected for crushing) and 15 (`after = true`:
/// fragments of at least [`super::MIN_FRAGMENT_BLOCKS`] blocks): EI, FI and SI against F_D in
/// three panels with the `{ei,fi,si}_vs_fd_{before,after}` fits. Skipped without data.
pub fn shape_vs_fd_figure(r: &StudyResults, after: bool) -> Option<Planned<ScatterPlot>> {
    let recs = if after { after_recs(r) } else { before_recs(r) };
    if recs.is_empty() {
        return None;
    }
    let (suffix, what, name, col) = if after {
        ("after", "after breakage", "fragments", canvas::PALETTE[1])
    } else {
        ("before", "before breakage", "grains", canvas::PALETTE[0])
    };
    let mut panels = Vec::new();
    let mut parts = Vec::new();
    let mut dropped = 0;
    for (i, (y, key)) in [(EI, "ei"), (FI, "fi"), (SI, "si")].into_iter().enumerate() {
        let letter = (b'a' + i as u8) as char;
        let (p, notes, d) = panel(
            r,
            &format!("({letter}) {}", key.to_uppercase()),
            &recs,
            suffix,
            FD,
            y,
            &format!("{key}_vs_fd_{suffix}"),
            name,
            col,
        );
        dropped += d;
        parts.push(format!(
            "({letter}) {}: {}",
            key.to_uppercase(),
            fits_sentence(&notes)
        ));
        panels.push(p);
    }
    if panels.iter().all(|p| p.points.is_empty()) {
        return None;
    }
    let (id, fig) = if after {
        ("fig15_shape_vs_fd_after", 15)
    } else {
        ("fig14_shape_vs_fd_before", 14)
    };
    Some(Planned {
        id,
        title: format!("Shape indexes against 3D fractal dimension {what}"),
        caption: format!(
            "Elongation EI = b/a, flatness FI = c/b and sphericity SI = (36πV²)^(1/3)/A against F_D for the \
             {} {name} {what}, with the fitted regressions (compared by MSE, as in the paper): {} \
             (paper Fig. {fig}).{}",
            recs.len(),
            parts.join("; "),
            dropped_note(dropped)
        ),
        plot: ScatterPlot { panels },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legend_avoids_data() {
        let xr = 0.0..1.0;
        let yr = 0.0..1.0;
        // Points along the rising diagonal fill lower-left and upper-right.
        let pts = (0..50).map(|i| (i as f64 / 49.0, i as f64 / 49.0));
        let pos = emptiest_corner(pts, &xr, &yr);
        assert!(matches!(pos, SeriesLabelPosition::UpperLeft));
        let pts = (0..50).map(|i| (i as f64 / 49.0, 1.0 - i as f64 / 49.0));
        assert!(matches!(
            emptiest_corner(pts, &xr, &yr),
            SeriesLabelPosition::UpperRight
        ));
    }
}
