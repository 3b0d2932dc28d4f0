//! Scatter figures of the paper's section 4 with the runner's regressions drawn over them:
//! F_D against size before and after breakage (Fig. 12), crushing strength against F_D
//! (Fig. 13), and the shape indexes EI, FI, SI against F_D before (Fig. 14) and after
//! (Fig. 15) breakage. Fits come from `StudyResults::fits` by relation name (`fd_vs_d_before`,
//! `strength_vs_fd`, `ei_vs_fd_after`, ...) and are evaluated in their own units (from their
//! column names), so they are drawn correctly on the mm / MPa axes.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::canvas::{self, column_to_si, fit_curve, font, pe, series_colour, sig, Plot};
use super::{dropped_note, fragments_after, grains_before, Planned};
use crate::results::{FitRecord, Morphology, StudyResults};

/// A fitted curve ready to draw.
pub(crate) struct FitLine {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One scatter panel in plot units.
pub struct ScatterPanel {
    pub(crate) title: String,
    pub(crate) x_label: String,
    pub(crate) y_label: String,
    pub(crate) points_label: String,
    pub(crate) points: Vec<(f64, f64)>,
    pub(crate) colour: RGBColor,
    pub(crate) fits: Vec<FitLine>,
}

pub struct ScatterPlot {
    pub(crate) panels: Vec<ScatterPanel>,
}

impl Plot for ScatterPlot {
    fn size(&self) -> (u32, u32) {
        let titled = self.panels.iter().any(|p| !p.title.is_empty());
        (
            self.panels.len() as u32 * canvas::PANEL_W,
            canvas::PANEL_H + if titled { 60 } else { 0 },
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let areas = root.split_evenly((1, self.panels.len()));
        for (p, a) in self.panels.iter().zip(&areas) {
            draw_scatter(&canvas::titled(a, &p.title)?, p)?;
        }
        Ok(())
    }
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
    let mut chart = ChartBuilder::on(area)
        .margin(24)
        .x_label_area_size(80)
        .y_label_area_size(110)
        .build_cartesian_2d(xr.clone(), yr.clone())
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .axis_desc_style(font(canvas::AXIS_DESC_PX))
        .label_style(font(canvas::TICK_PX))
        .x_label_formatter(&canvas::tick)
        .y_label_formatter(&canvas::tick)
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(pe)?;
    let col = p.colour;
    chart
        .draw_series(
            p.points
                .iter()
                .map(|q| Circle::new(*q, 7, col.mix(0.8).filled())),
        )
        .map_err(pe)?
        .label(p.points_label.clone())
        .legend(move |(x, y)| Circle::new((x + 18, y), 8, col.mix(0.8).filled()));
    for (i, f) in p.fits.iter().enumerate() {
        // Fit colours skip the two used for points (before / after); the line pattern differs
        // too, since competing fits often lie on top of each other.
        let fc = series_colour(i + 2);
        let style = fc.stroke_width(canvas::LINE_W);
        let segs: [[i32; 2]; 3] = match i % 3 {
            0 => [[0, 12], [12, 24], [24, 36]],
            1 => [[0, 10], [15, 25], [30, 36]],
            _ => [[0, 4], [14, 18], [28, 32]],
        };
        let legend = move |(x, y): (i32, i32)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(segs[0][0], 0), (segs[0][1], 0)], style)
                + PathElement::new(vec![(segs[1][0], 0), (segs[1][1], 0)], style)
                + PathElement::new(vec![(segs[2][0], 0), (segs[2][1], 0)], style)
        };
        let pts = f.points.iter().copied();
        match i % 3 {
            0 => chart.draw_series(LineSeries::new(pts, style)).map_err(pe)?,
            1 => chart
                .draw_series(DashedLineSeries::new(pts, 16, 10, style))
                .map_err(pe)?,
            _ => chart
                .draw_series(DashedLineSeries::new(pts, 5, 9, style))
                .map_err(pe)?,
        }
        .label(f.label.clone())
        .legend(legend);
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

/// An axis: its label, SI factor and unit name (for MSE), and how to read it from a record.
#[derive(Clone, Copy)]
struct Axis {
    label: &'static str,
    to_si: f64,
    unit: &'static str,
    get: fn(&Morphology) -> f64,
}

const D_MM: Axis = Axis {
    label: "Particle size d (mm)",
    to_si: 1e-3,
    unit: "mm",
    get: |m| m.d_eq_m * 1e3,
};
const FD: Axis = Axis {
    label: "3D fractal dimension F_D",
    to_si: 1.0,
    unit: "",
    get: |m| m.fd,
};
const EI: Axis = Axis {
    label: "Elongation index EI = b/a",
    to_si: 1.0,
    unit: "",
    get: |m| m.ei,
};
const FI: Axis = Axis {
    label: "Flatness index FI = c/b",
    to_si: 1.0,
    unit: "",
    get: |m| m.fi,
};
const SI: Axis = Axis {
    label: "Sphericity index SI",
    to_si: 1.0,
    unit: "",
    get: |m| m.si,
};

/// The fits of `relation`, as lines over the x range of `points`, and a caption fragment.
fn fits_for(
    r: &StudyResults,
    relation: &str,
    points: &[(f64, f64)],
    x_to_si: f64,
    y_to_si: f64,
    y_unit: &str,
) -> (Vec<FitLine>, Vec<String>) {
    let mut lines = Vec::new();
    let mut notes = Vec::new();
    if points.is_empty() {
        return (lines, notes);
    }
    let lo = points.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    if hi <= lo {
        return (lines, notes);
    }
    let fits: Vec<&FitRecord> = r.fits.iter().filter(|f| f.relation == relation).collect();
    for f in fits {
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
                notes.push(format!("{text} (n = {})", f.n));
                lines.push(FitLine {
                    label: text,
                    points,
                });
            }
            None => notes.push(format!(
                "{} fit not drawn (unknown model or bad parameters {:?})",
                f.model, f.params
            )),
        }
    }
    (lines, notes)
}

#[allow(clippy::too_many_arguments)]
fn panel(
    r: &StudyResults,
    title: &str,
    recs: &[&Morphology],
    x: Axis,
    y: Axis,
    relation: &str,
    points_label: &str,
    colour: RGBColor,
) -> (ScatterPanel, Vec<String>, usize) {
    let (points, dropped) = canvas::finite_points(recs.iter().map(|m| ((x.get)(m), (y.get)(m))));
    let (fits, notes) = fits_for(r, relation, &points, x.to_si, y.to_si, y.unit);
    (
        ScatterPanel {
            title: title.into(),
            x_label: x.label.into(),
            y_label: y.label.into(),
            points_label: format!("{points_label} (n = {})", points.len()),
            points,
            colour,
            fits,
        },
        notes,
        dropped,
    )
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
    let before: Vec<&Morphology> = grains_before(r).iter().map(|g| &g.morphology).collect();
    let after: Vec<&Morphology> = fragments_after(r).iter().map(|f| &f.morphology).collect();
    let mut panels = Vec::new();
    let mut parts = Vec::new();
    let mut dropped = 0;
    for (recs, rel, what, name, col) in [
        (
            &before,
            "fd_vs_d_before",
            "before breakage",
            "grains",
            canvas::PALETTE[0],
        ),
        (
            &after,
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
    let (points, dropped) = canvas::finite_points(r.grains.iter().filter_map(|g| {
        g.crush
            .as_ref()
            .map(|c| (g.morphology.fd, c.sigma_f_pa / 1e6))
    }));
    if points.is_empty() {
        return None;
    }
    let (fits, notes) = fits_for(r, "strength_vs_fd", &points, 1.0, 1e6, "MPa");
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
                y_label: "Crushing strength σ_f (MPa)".into(),
                points_label: format!("crushed grains (n = {n})"),
                points,
                colour: canvas::PALETTE[0],
                fits,
            }],
        },
    })
}

/// Figs. 14 (`after = false`: grains selected for crushing) and 15 (`after = true`:
/// fragments of at least [`super::MIN_FRAGMENT_BLOCKS`] blocks): EI, FI and SI against F_D in
/// three panels with the `{ei,fi,si}_vs_fd_{before,after}` fits. Skipped without data.
pub fn shape_vs_fd_figure(r: &StudyResults, after: bool) -> Option<Planned<ScatterPlot>> {
    let recs: Vec<&Morphology> = if after {
        fragments_after(r).iter().map(|f| &f.morphology).collect()
    } else {
        grains_before(r).iter().map(|g| &g.morphology).collect()
    };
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
