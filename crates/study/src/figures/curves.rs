//! Force–displacement figures: curves at several loading rates (paper Fig. 5), typical
//! simulated curves of several grains (Fig. 9b) and laboratory curves (Fig. 6), each with the
//! detected catastrophic splitting peak marked.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::canvas::{self, cell, decimate, pe, series_colour, Plot, Table};
use super::text::{self, font};
use super::{dropped_note, Planned, StudyFigureError};
use crate::results::{Curve, StudyResults};

/// Most curves drawn in one chart: beyond this the lines hide each other.
pub const MAX_CURVES: usize = 6;
/// Most points drawn per curve (min/max-preserving decimation, see `canvas::decimate`).
const MAX_POINTS: usize = 1500;

/// One curve in plot units (mm, N) with its peak.
pub(crate) struct Series {
    /// The curve's name in the CSV ("v = 0.5 m/s", "grain 3", the lab test's name).
    pub name: String,
    /// Its legend entry (name and splitting force).
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub peak: Option<(f64, f64)>,
}

/// A single force–displacement chart.
pub struct CurvesPlot {
    pub(crate) series: Vec<Series>,
}

/// Converts a curve to (mm, N) points, its peak, and how many samples were not finite.
/// Errors when the two columns differ in length or the peak index is outside the curve:
/// a peak drawn at the wrong place would be a silent wrong result.
fn to_series(c: &Curve, name: String, figure: &str) -> Result<(Series, usize), StudyFigureError> {
    if c.displacement_m.len() != c.force_n.len() {
        return Err(StudyFigureError::Data {
            figure: figure.into(),
            reason: format!(
                "curve '{}' has {} displacements but {} forces",
                c.name,
                c.displacement_m.len(),
                c.force_n.len()
            ),
        });
    }
    let peak = match c.peak_index {
        Some(i) if i >= c.force_n.len() => {
            return Err(StudyFigureError::Data {
                figure: figure.into(),
                reason: format!(
                    "curve '{}': peak index {i} outside its {} samples",
                    c.name,
                    c.force_n.len()
                ),
            })
        }
        Some(i) => Some((c.displacement_m[i] * 1e3, c.force_n[i]))
            .filter(|(x, y)| x.is_finite() && y.is_finite()),
        None => None,
    };
    let (pts, dropped) = canvas::finite_points(
        c.displacement_m
            .iter()
            .zip(&c.force_n)
            .map(|(d, f)| (d * 1e3, *f)),
    );
    Ok((
        Series {
            label: format!("{name}{}", peak_text(c)),
            name,
            points: decimate(&pts, MAX_POINTS),
            peak,
        },
        dropped,
    ))
}

/// Evenly spread picks of `k` out of `n` items (first and last included), so that the chart
/// shows the range of behaviours rather than the first few grains.
pub(crate) fn spread(n: usize, k: usize) -> Vec<usize> {
    if n <= k {
        return (0..n).collect();
    }
    if k == 1 {
        return vec![n / 2];
    }
    let mut v: Vec<usize> = (0..k)
        .map(|i| ((i as f64) * (n - 1) as f64 / (k - 1) as f64).round() as usize)
        .collect();
    v.dedup();
    v
}

impl Plot for CurvesPlot {
    fn size(&self) -> (u32, u32) {
        (canvas::PANEL_W + 200, canvas::PANEL_H)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        draw_curves(root, &self.series)
    }

    /// The drawn points of every curve (`kind` = `curve`; decimated as drawn, see
    /// `MAX_POINTS`; the full curves are in the study results) and its detected splitting
    /// peak (`kind` = `peak`).
    fn table(&self) -> Table {
        let mut t = Table::new(&["curve", "kind", "displacement_mm", "force_n"]);
        for s in &self.series {
            for (d, f) in &s.points {
                t.rows
                    .push(vec![s.name.clone(), "curve".into(), cell(*d), cell(*f)]);
            }
            if let Some((d, f)) = s.peak {
                t.rows
                    .push(vec![s.name.clone(), "peak".into(), cell(d), cell(f)]);
            }
        }
        t
    }
}

/// Radius and stroke of the ring marking a detected splitting peak, in the plot and in the
/// legend. The ring alone is the marker (the curve through its centre tells whose peak it
/// is), so the legend swatch is exactly what the plot shows.
const PEAK_RING_R: i32 = 11;
const PEAK_RING_W: u32 = 3;

fn peak_ring<C>(at: C) -> Circle<C, i32> {
    Circle::new(at, PEAK_RING_R, BLACK.stroke_width(PEAK_RING_W))
}

pub(crate) fn draw_curves<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    series: &[Series],
) -> Result<(), String> {
    let xr = canvas::from_zero_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let yr = canvas::from_zero_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let yr = yr.start..(yr.end * 1.04);
    let mut chart = ChartBuilder::on(area)
        .margin(24)
        .x_label_area_size(80)
        .y_label_area_size(100)
        .build_cartesian_2d(xr, yr)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("Displacement (mm)")
        .y_desc("Force (N)")
        .axis_desc_style(font(canvas::AXIS_DESC_PX))
        .label_style(font(canvas::TICK_PX))
        .x_label_formatter(&text::tick)
        .y_label_formatter(&text::tick)
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(pe)?;
    for (i, s) in series.iter().enumerate() {
        let col = series_colour(i);
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                col.stroke_width(canvas::LINE_W),
            ))
            .map_err(pe)?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 36, y)], col.stroke_width(canvas::LINE_W))
            });
    }
    let peaks: Vec<(usize, (f64, f64))> = series
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.peak.map(|p| (i, p)))
        .collect();
    if !peaks.is_empty() {
        chart
            .draw_series(peaks.iter().map(|(_, p)| peak_ring(*p)))
            .map_err(pe)?
            .label("detected splitting peak")
            .legend(move |(x, y)| peak_ring((x + 18, y)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(16)
        .legend_area_size(50)
        .label_font(font(canvas::LEGEND_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(150, 150, 150))
        .draw()
        .map_err(pe)?;
    Ok(())
}

/// Legend suffix: the splitting force in words (a legend entry is one plotters text, which
/// cannot draw the subscript of F_f).
fn peak_text(c: &Curve) -> String {
    match c.peak_index.and_then(|i| c.force_n.get(i)) {
        Some(f) => format!(", splitting peak {} N", text::sig(*f, 3)),
        None => ", no peak detected".into(),
    }
}

/// Fig. 5: the loading-rate sweep (one grain crushed at several platen velocities), from
/// `rate_sweep`. Skipped when there is no sweep.
pub fn rate_sweep_figure(
    r: &StudyResults,
) -> Result<Option<Planned<CurvesPlot>>, StudyFigureError> {
    const ID: &str = "fig05_loading_rates";
    if r.rate_sweep.is_empty() {
        return Ok(None);
    }
    let mut sweep: Vec<&(f64, Curve)> = r.rate_sweep.iter().collect();
    // Fastest first, as the peak force decreases towards the quasi-static value.
    sweep.sort_by(|a, b| b.0.total_cmp(&a.0));
    let picks = spread(sweep.len(), MAX_CURVES);
    let mut series = Vec::new();
    let mut dropped = 0;
    for &i in &picks {
        let (v, c) = sweep[i];
        let (s, d) = to_series(c, format!("v = {} m/s", text::short(*v, 3)), ID)?;
        dropped += d;
        series.push(s);
    }
    let caption = format!(
        "Force–displacement curves of one grain crushed at {} platen velocities ({} shown, from {} to {} m/s). \
         The circles mark the detected catastrophic splitting peak; the peak force should settle as the \
         velocity decreases towards quasi-static loading (paper Fig. 5).{}",
        sweep.len(),
        series.len(),
        text::short(sweep.last().map(|s| s.0).unwrap_or(f64::NAN), 3),
        text::short(sweep[0].0, 3),
        dropped_note(dropped)
    );
    Ok(Some(Planned {
        id: ID,
        title: "Force–displacement curves at several loading rates".into(),
        caption,
        plot: CurvesPlot { series },
    }))
}

/// Fig. 9b (simulation) / Fig. 6 layout: curves of up to [`MAX_CURVES`] crushed grains chosen
/// evenly across the range of strengths (weakest and strongest included), with the detected
/// splitting peak marked. Skipped when no crushed grain has a curve.
pub fn simulated_curves_figure(
    r: &StudyResults,
) -> Result<Option<Planned<CurvesPlot>>, StudyFigureError> {
    const ID: &str = "fig09b_force_displacement";
    let mut crushed: Vec<(u32, &crate::results::CrushOutcome)> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref().map(|c| (g.label, c)))
        .filter(|(_, c)| !c.curve.force_n.is_empty())
        .collect();
    if crushed.is_empty() {
        return Ok(None);
    }
    crushed.sort_by(|a, b| {
        a.1.sigma_f_pa
            .total_cmp(&b.1.sigma_f_pa)
            .then(a.0.cmp(&b.0))
    });
    let picks = spread(crushed.len(), MAX_CURVES);
    let mut series = Vec::new();
    let mut dropped = 0;
    for &i in &picks {
        let (label, c) = crushed[i];
        let (s, d) = to_series(&c.curve, format!("grain {label}"), ID)?;
        dropped += d;
        series.push(s);
    }
    let caption = format!(
        "Simulated force–displacement curves of {} of the {} crushed grains, chosen evenly from the weakest \
         to the strongest. Displacement is the platen closure; force is the platen force. The circles mark \
         the detected catastrophic splitting peak (the last major drop, not the asperity drops before it), \
         whose force gives the strength σ_f = F_f / d² (paper Figs. 6 and 9b).{}",
        series.len(),
        crushed.len(),
        dropped_note(dropped)
    );
    Ok(Some(Planned {
        id: ID,
        title: "Typical force–displacement curves (simulation)".into(),
        caption,
        plot: CurvesPlot { series },
    }))
}

/// Fig. 6: laboratory force–displacement curves (up to [`MAX_CURVES`], spread over the
/// tests as given) with their detected splitting peak. Skipped when no lab curves were given.
pub fn lab_curves_figure(
    r: &StudyResults,
) -> Result<Option<Planned<CurvesPlot>>, StudyFigureError> {
    const ID: &str = "fig06_lab_force_displacement";
    let curves: Vec<&Curve> = r
        .lab_curves
        .iter()
        .filter(|c| !c.force_n.is_empty())
        .collect();
    if curves.is_empty() {
        return Ok(None);
    }
    let picks = spread(curves.len(), MAX_CURVES);
    let mut series = Vec::new();
    let mut dropped = 0;
    for &i in &picks {
        let c = curves[i];
        let mut name: String = c.name.chars().take(28).collect();
        if name.is_empty() {
            name = format!("test {}", i + 1);
        }
        let (s, d) = to_series(c, name, ID)?;
        dropped += d;
        series.push(s);
    }
    let caption = format!(
        "Laboratory force–displacement curves ({} of {} tests shown). The circles mark the detected \
         catastrophic splitting peak used for the lab strengths (paper Fig. 6).{}",
        series.len(),
        curves.len(),
        dropped_note(dropped)
    );
    Ok(Some(Planned {
        id: ID,
        title: "Force–displacement curves (laboratory)".into(),
        caption,
        plot: CurvesPlot { series },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_picks_ends() {
        assert_eq!(spread(3, 6), vec![0, 1, 2]);
        assert_eq!(spread(11, 3), vec![0, 5, 10]);
        assert_eq!(spread(20, 6), vec![0, 4, 8, 11, 15, 19]);
    }

    #[test]
    fn bad_peak_index_is_an_error() {
        let c = Curve {
            displacement_m: vec![0.0, 1e-5],
            force_n: vec![0.0, 10.0],
            peak_index: Some(5),
            name: "x".into(),
        };
        assert!(to_series(&c, "x".into(), "f").is_err());
        let c = Curve {
            force_n: vec![0.0],
            ..c
        };
        assert!(to_series(&c, "x".into(), "f").is_err());
    }

    #[test]
    fn series_is_in_mm() {
        let c = Curve {
            displacement_m: vec![0.0, 1e-4, 2e-4],
            force_n: vec![0.0, 50.0, f64::NAN],
            peak_index: Some(1),
            name: "g".into(),
        };
        let (s, dropped) = to_series(&c, "g".into(), "f").unwrap();
        assert_eq!(dropped, 1);
        assert_eq!(s.points, vec![(0.0, 0.0), (0.1, 50.0)]);
        assert_eq!(s.peak, Some((0.1, 50.0)));
    }
}
