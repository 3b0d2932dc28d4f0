//! Size histograms before and after breakage (paper Fig. 11): counts of the volume-equivalent
//! diameter d = (6V/pi)^(1/3) of the grains selected for crushing and of the fragments,
//! binned with `grainbreak_stats::histogram` on round bin widths.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::canvas::{self, cell, pe, Plot, Table};
use super::text::{self, font, sig};
use super::{dropped_note, fragments_after, grains_before, Planned, StudyFigureError};
use crate::results::StudyResults;

/// Target number of bins; the width is rounded to 1, 2 or 5 times a power of ten, so the
/// actual count is between about 5 and 15.
const TARGET_BINS: f64 = 10.0;

/// Round bin edges covering `values` (finite, non-empty): width 1, 2 or 5 x 10^k close to
/// span / 10, edges on multiples of the width so that they read as round sizes.
pub fn nice_edges(values: &[f64]) -> Vec<f64> {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    let raw = if span > 0.0 {
        span / TARGET_BINS
    } else {
        (lo.abs() * 0.05).max(1e-9)
    };
    let p = 10f64.powf(raw.log10().floor());
    let w = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|w| *w >= raw * 0.999)
        .unwrap_or(10.0 * p);
    let mut start = (lo / w).floor();
    let mut end = (hi / w).ceil();
    // Rounding of lo / w can put the first edge just above lo (or the last below hi).
    if start * w > lo {
        start -= 1.0;
    }
    if end * w < hi {
        end += 1.0;
    }
    if end <= start {
        end = start + 1.0;
    }
    let n = (end - start).round() as usize;
    // Integer multiples of w rather than repeated addition: no drift in the printed edges.
    (0..=n).map(|i| (start + i as f64) * w).collect()
}

/// One histogram panel in plot units (mm).
pub struct HistPanel {
    pub(crate) title: String,
    /// CSV: "before" (grains selected for crushing) or "after" (fragments).
    pub(crate) set: &'static str,
    pub(crate) hist: grainbreak_stats::Histogram,
    pub(crate) n: usize,
    pub(crate) mean_mm: f64,
    pub(crate) colour: RGBColor,
}

pub struct SizePlot {
    pub(crate) panels: Vec<HistPanel>,
}

impl Plot for SizePlot {
    fn size(&self) -> (u32, u32) {
        (
            self.panels.len() as u32 * canvas::PANEL_W,
            canvas::PANEL_H + 60,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let areas = root.split_evenly((1, self.panels.len()));
        for (p, a) in self.panels.iter().zip(&areas) {
            draw_hist(&text::titled(a, &p.title)?, p)?;
        }
        Ok(())
    }

    /// One row per bar: its bin edges (mm) and count.
    fn table(&self) -> Table {
        let mut t = Table::new(&["set", "bin_lo_mm", "bin_hi_mm", "count"]);
        for p in &self.panels {
            for (c, w) in p.hist.counts.iter().zip(p.hist.edges.windows(2)) {
                t.rows
                    .push(vec![p.set.into(), cell(w[0]), cell(w[1]), c.to_string()]);
            }
        }
        t
    }
}

fn draw_hist<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &HistPanel,
) -> Result<(), String> {
    let e = &p.hist.edges;
    let (x0, x1) = (e[0], e[e.len() - 1]);
    let ymax = p.hist.counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let mut chart = ChartBuilder::on(area)
        .margin(24)
        .x_label_area_size(80)
        .y_label_area_size(100)
        .build_cartesian_2d(x0..x1, 0.0..ymax * 1.18)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_desc("Particle size d (mm)")
        .y_desc("Number of particles")
        .axis_desc_style(font(canvas::AXIS_DESC_PX))
        .label_style(font(canvas::TICK_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(215, 215, 215))
        .y_label_formatter(&|v| {
            if (v - v.round()).abs() < 1e-9 {
                format!("{}", v.round() as i64)
            } else {
                String::new()
            }
        })
        .draw()
        .map_err(pe)?;
    let col = p.colour;
    chart
        .draw_series(
            p.hist.counts.iter().zip(e.windows(2)).map(|(&c, w)| {
                Rectangle::new([(w[0], 0.0), (w[1], c as f64)], col.mix(0.75).filled())
            }),
        )
        .map_err(pe)?
        .label(format!("n = {}, mean d = {} mm", p.n, sig(p.mean_mm, 3)))
        .legend(move |(x, y)| {
            // A bar in small: the same fill and the same 1 px black outline.
            EmptyElement::at((x, y))
                + Rectangle::new([(0, -9), (30, 9)], col.mix(0.75).filled())
                + Rectangle::new([(0, -9), (30, 9)], BLACK.stroke_width(1))
        });
    chart
        .draw_series(
            p.hist.counts.iter().zip(e.windows(2)).map(|(&c, w)| {
                Rectangle::new([(w[0], 0.0), (w[1], c as f64)], BLACK.stroke_width(1))
            }),
        )
        .map_err(pe)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .margin(16)
        .legend_area_size(46)
        .label_font(font(canvas::LEGEND_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(150, 150, 150))
        .draw()
        .map_err(pe)?;
    Ok(())
}

fn panel(
    title: &str,
    set: &'static str,
    d_mm: &[f64],
    colour: RGBColor,
) -> Result<HistPanel, StudyFigureError> {
    let hist = grainbreak_stats::histogram(d_mm, &nice_edges(d_mm)).map_err(|e| {
        StudyFigureError::Data {
            figure: "fig11_size_histograms".into(),
            reason: e.to_string(),
        }
    })?;
    Ok(HistPanel {
        title: title.into(),
        set,
        hist,
        n: d_mm.len(),
        mean_mm: d_mm.iter().sum::<f64>() / d_mm.len() as f64,
        colour,
    })
}

/// Fig. 11: (a) d of the grains selected for crushing, (b) d of the fragments of at least
/// [`super::MIN_FRAGMENT_BLOCKS`] blocks. A panel without data is left out; the figure is
/// skipped when both are empty.
pub fn size_histogram_figure(
    r: &StudyResults,
) -> Result<Option<Planned<SizePlot>>, StudyFigureError> {
    let split = |v: Vec<f64>| {
        let n = v.len();
        let kept: Vec<f64> = v
            .into_iter()
            .filter(|x| x.is_finite() && *x > 0.0)
            .collect();
        let dropped = n - kept.len();
        (kept, dropped)
    };
    let (before, db) = split(
        grains_before(r)
            .iter()
            .map(|g| g.morphology.d_eq_m * 1e3)
            .collect(),
    );
    let (after, da) = split(
        fragments_after(r)
            .iter()
            .map(|f| f.morphology.d_eq_m * 1e3)
            .collect(),
    );
    let mut panels = Vec::new();
    let mut parts = Vec::new();
    if !before.is_empty() {
        panels.push(panel(
            &format!("({}) before breakage", (b'a' + panels.len() as u8) as char),
            "before",
            &before,
            canvas::PALETTE[0],
        )?);
        parts.push(format!(
            "({}) the {} grains selected for crushing",
            (b'a' + parts.len() as u8) as char,
            before.len()
        ));
    }
    if !after.is_empty() {
        panels.push(panel(
            &format!("({}) after breakage", (b'a' + panels.len() as u8) as char),
            "after",
            &after,
            canvas::PALETTE[1],
        )?);
        let fines = r.fragments.len() - fragments_after(r).len();
        parts.push(format!(
            "({}) their {} fragments of at least {} blocks ({} single-block fines below the block scale \
             are left out, as the paper leaves out its < 0.2 mm powder)",
            (b'a' + parts.len() as u8) as char,
            after.len(),
            super::MIN_FRAGMENT_BLOCKS,
            fines
        ));
    }
    if panels.is_empty() {
        return Ok(None);
    }
    let caption = format!(
        "Distribution of the volume-equivalent particle size d = (6V/π)^(1/3): {} (paper Fig. 11).{}",
        parts.join("; "),
        dropped_note(db + da)
    );
    Ok(Some(Planned {
        id: "fig11_size_histograms",
        title: "Particle size before and after breakage".into(),
        caption,
        plot: SizePlot { panels },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_edges_are_round_and_cover() {
        let e = nice_edges(&[1.23, 1.87, 1.5]);
        assert!((e[1] - e[0] - 0.1).abs() < 1e-12, "{e:?}");
        assert!(
            (e[0] - 1.2).abs() < 1e-12 && (e.last().unwrap() - 1.9).abs() < 1e-12,
            "{e:?}"
        );
        let e = nice_edges(&[0.05, 0.93]);
        assert!((e[1] - e[0] - 0.1).abs() < 1e-12 && e[0] == 0.0, "{e:?}");
        let e = nice_edges(&[0.2, 0.2]);
        assert_eq!(e.len(), 2);
        assert!(e[0] <= 0.2 && e[1] > 0.2);
        // Every value is counted.
        let v = [1.2, 1.35, 1.4, 1.8];
        let h = grainbreak_stats::histogram(&v, &nice_edges(&v)).unwrap();
        assert_eq!(h.counts.iter().sum::<u64>(), 4);
        assert_eq!(h.below + h.above, 0);
    }
}
