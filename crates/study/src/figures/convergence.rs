//! The N_c convergence figure: mean strength sigma_f = F_f / d^2 against the number of
//! Voronoi cells (log axis), one line per grain and bond-section mode, with +-1 seed-to-seed
//! standard deviation as error bars (`grainbreak convergence`, issue 14 item 3).

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

use super::canvas::{self, cell, pe, series_colour, Plot, Table};
use super::text::{self, font};
use super::StudyFigureError;
use crate::convergence::Convergence;

/// One (grain, section) line: (N_c, mean MPa, standard deviation MPa; NaN for one seed).
struct Line {
    name: String,
    points: Vec<(f64, f64, f64)>,
}

struct ConvergencePlot {
    lines: Vec<Line>,
}

impl Plot for ConvergencePlot {
    fn size(&self) -> (u32, u32) {
        (canvas::PANEL_W + 200, canvas::PANEL_H)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let mut levels: Vec<f64> = self
            .lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.0))
            .collect();
        levels.sort_by(f64::total_cmp);
        levels.dedup();
        let (lo, hi) = (levels[0], levels[levels.len() - 1]);
        let yr = canvas::from_zero_range(self.lines.iter().flat_map(|l| {
            l.points
                .iter()
                .map(|p| p.1 + if p.2.is_finite() { p.2 } else { 0.0 })
        }));
        let yr = yr.start..(yr.end * 1.08);
        let mut chart = ChartBuilder::on(root)
            .margin(24)
            .x_label_area_size(80)
            .y_label_area_size(100)
            .build_cartesian_2d((lo / 1.2..hi * 1.2).log_scale().with_key_points(levels), yr)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("Number of Voronoi cells")
            .y_desc("Mean crushing strength (MPa)")
            .axis_desc_style(font(canvas::AXIS_DESC_PX))
            .label_style(font(canvas::TICK_PX))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&text::tick)
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(pe)?;
        for (i, l) in self.lines.iter().enumerate() {
            let col = series_colour(i);
            chart
                .draw_series(LineSeries::new(
                    l.points.iter().map(|p| (p.0, p.1)),
                    col.stroke_width(canvas::LINE_W),
                ))
                .map_err(pe)?
                .label(l.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 36, y)], col.stroke_width(canvas::LINE_W))
                });
            // +-1 standard deviation: a vertical bar with caps (3 % of N_c each side).
            let bars = l.points.iter().filter(|p| p.2.is_finite()).flat_map(|p| {
                let (x, lo, hi) = (p.0, p.1 - p.2, p.1 + p.2);
                [
                    vec![(x, lo), (x, hi)],
                    vec![(x / 1.03, lo), (x * 1.03, lo)],
                    vec![(x / 1.03, hi), (x * 1.03, hi)],
                ]
            });
            chart
                .draw_series(bars.map(|v| PathElement::new(v, col.stroke_width(2))))
                .map_err(pe)?;
            chart
                .draw_series(
                    l.points
                        .iter()
                        .map(|p| Circle::new((p.0, p.1), 6, col.filled())),
                )
                .map_err(pe)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .margin(16)
            .legend_area_size(50)
            .label_font(font(canvas::LEGEND_PX))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(150, 150, 150))
            .draw()
            .map_err(pe)?;
        Ok(())
    }

    fn table(&self) -> Table {
        let mut t = Table::new(&["series", "n_cells", "mean_sigma_f_mpa", "sd_sigma_f_mpa"]);
        for l in &self.lines {
            for p in &l.points {
                t.rows
                    .push(vec![l.name.clone(), cell(p.0), cell(p.1), cell(p.2)]);
            }
        }
        t
    }
}

/// Draws `out_dir/convergence_figure.png` and `.svg` (and its data as `.csv`) for `c`.
pub fn write_convergence_figure(
    c: &Convergence,
    out_dir: &Path,
) -> Result<(PathBuf, PathBuf), StudyFigureError> {
    let mut lines: Vec<Line> = Vec::new();
    for x in &c.cells {
        let name = format!("{}, {}", x.grain, x.section);
        let sd = x.cv_sigma_f * x.mean_sigma_f_pa * 1e-6;
        let p = (x.n_cells as f64, x.mean_sigma_f_pa * 1e-6, sd);
        match lines.iter_mut().find(|l| l.name == name) {
            Some(l) => l.points.push(p),
            None => lines.push(Line {
                name,
                points: vec![p],
            }),
        }
    }
    for l in &mut lines {
        l.points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    if lines.is_empty() {
        return Err(StudyFigureError::Data {
            figure: "convergence".into(),
            reason: "no convergence cell to draw".into(),
        });
    }
    canvas::write_plot(&ConvergencePlot { lines }, out_dir, "convergence_figure")
}
