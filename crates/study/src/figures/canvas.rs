//! What every figure shares: the embedded font, the sizes and colours, writing one drawing to
//! both PNG (bitmap backend, encoded with the `image` crate) and SVG, atomically, and the small
//! numeric helpers (axis ranges, unit conversion of fitted curves, curve decimation).

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::StudyFigureError;

/// Font family under which the embedded DejaVu Sans is registered. "sans-serif" so that the
/// SVG files (which name the family rather than embedding glyphs) render with the viewer's
/// sans-serif face, and the PNGs with DejaVu Sans, the same on every machine.
pub(crate) const FONT: &str = "sans-serif";

/// DejaVu Sans reduced to Latin, Greek and mathematical symbols (see
/// `crates/study/assets/fonts/README.md`). Embedded rather than found through fontconfig so
/// that PNG text does not depend on which fonts a machine has installed.
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");

/// Registers the embedded font once per process. plotters' `ab_glyph` backend keeps a global
/// font table; registering twice is harmless but wasteful.
pub(crate) fn ensure_font() -> Result<(), StudyFigureError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
            && plotters::style::register_font(FONT, FontStyle::Bold, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(StudyFigureError::Font)
    }
}

/// Pixel sizes. Figures are drawn at about twice a journal column's 100-dpi size so that the
/// PNG stays sharp when scaled down; fonts are sized for that (30 px labels ~ 10 pt at print
/// width).
pub(crate) const PANEL_W: u32 = 1000;
pub(crate) const PANEL_H: u32 = 800;
pub(crate) const AXIS_DESC_PX: u32 = 30;
pub(crate) const TICK_PX: u32 = 24;
pub(crate) const LEGEND_PX: u32 = 22;
pub(crate) const PANEL_TITLE_PX: u32 = 30;
pub(crate) const LINE_W: u32 = 3;

/// A colour-blind-friendly qualitative palette (Okabe & Ito 2008, with black last) for the
/// series of one chart.
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 94, 60),
    RGBColor(0, 0, 0),
];

/// The i-th series colour (cycling).
pub(crate) fn series_colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// One drawing that can be sent to any plotters backend. A trait rather than a closure
/// because the same drawing code must be instantiated for two backend types.
pub(crate) trait Plot {
    /// Canvas size in pixels (SVG user units).
    fn size(&self) -> (u32, u32);
    /// Draws onto `root` (already filled white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Maps any plotters error to its message (the figure id is attached by the caller).
pub(crate) fn pe<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws `plot` twice, to `<out_dir>/<id>.png` and `<out_dir>/<id>.svg`, each written
/// atomically (temporary file in the same folder, then rename). Returns (png, svg).
pub(crate) fn write_plot<P: Plot>(
    plot: &P,
    out_dir: &Path,
    id: &str,
) -> Result<(PathBuf, PathBuf), StudyFigureError> {
    ensure_font()?;
    let (w, h) = plot.size();
    let perr = |message: String| StudyFigureError::Plot {
        figure: id.to_string(),
        message,
    };

    let mut rgb = vec![255u8; (w as usize) * (h as usize) * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| perr(pe(e)))?;
        plot.draw(&root).map_err(perr)?;
        root.present().map_err(|e| perr(pe(e)))?;
    }
    let img = image::RgbImage::from_raw(w, h, rgb)
        .ok_or_else(|| perr("bitmap buffer has the wrong length".into()))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| perr(format!("PNG encoding: {e}")))?;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| perr(pe(e)))?;
        plot.draw(&root).map_err(perr)?;
        root.present().map_err(|e| perr(pe(e)))?;
    }

    let png_path = out_dir.join(format!("{id}.png"));
    let svg_path = out_dir.join(format!("{id}.svg"));
    grainbreak_volume::atomic::write_atomic_bytes(&png_path, &png).map_err(|source| {
        StudyFigureError::Write {
            path: png_path.clone(),
            source,
        }
    })?;
    grainbreak_volume::atomic::write_atomic_bytes(&svg_path, svg.as_bytes()).map_err(|source| {
        StudyFigureError::Write {
            path: svg_path.clone(),
            source,
        }
    })?;
    Ok((png_path, svg_path))
}

/// Axis range covering `values` with 5 % padding each side; a constant or single value gets
/// +-5 % of its magnitude (or +-0.5 at zero) so that the axis is never empty.
pub(crate) fn padded_range<I: IntoIterator<Item = f64>>(values: I) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let span = hi - lo;
    if span <= f64::EPSILON * hi.abs().max(1.0) {
        let d = if lo == 0.0 { 0.5 } else { 0.05 * lo.abs() };
        return (lo - d)..(hi + d);
    }
    (lo - 0.05 * span)..(hi + 0.05 * span)
}

/// Like [`padded_range`] but starting at 0 when all values are >= 0 (forces, sizes, counts:
/// the origin is meaningful and a truncated axis would exaggerate differences).
pub(crate) fn from_zero_range<I: IntoIterator<Item = f64>>(values: I) -> Range<f64> {
    let r = padded_range(values);
    if r.start >= 0.0 || (r.start < 0.0 && r.start > -0.06 * r.end) {
        0.0..r.end.max(f64::MIN_POSITIVE)
    } else {
        r
    }
}

/// The SI factor of the unit named by a fit's column name (`d_mm` -> 1e-3, `sigma_f_mpa` ->
/// 1e6), by grainbreak-stats' column-name unit rule; 1 for dimensionless names (`fd`, `ei`)
/// and names without a recognised suffix, which the study stores in SI.
pub(crate) fn column_to_si(column: &str) -> f64 {
    grainbreak_stats::units::unit_from_column(column)
        .map(|u| u.to_si)
        .unwrap_or(1.0)
}

/// Evaluates a stored regression at plot coordinates. `plot_x_to_si` and `plot_y_to_si` are
/// the SI factors of the plot's axes (1e-3 for an axis in mm); the fit's own units come from
/// its column names, so a fit made in mm is drawn correctly on any axis.
/// Returns `None` for a model name grainbreak-stats does not know or too few parameters.
pub(crate) fn fit_curve(
    fit: &crate::results::FitRecord,
    plot_x_to_si: f64,
    plot_y_to_si: f64,
    x_range: Range<f64>,
    n: usize,
) -> Option<Vec<(f64, f64)>> {
    let model: grainbreak_stats::Model = fit.model.parse().ok()?;
    let need = if model == grainbreak_stats::Model::ExpOffset {
        3
    } else {
        2
    };
    if fit.params.len() < need || fit.params.iter().take(need).any(|p| !p.is_finite()) {
        return None;
    }
    let reg = grainbreak_stats::RegressionFit {
        model,
        formula: model.formula().to_string(),
        a: fit.params[0],
        b: fit.params[1],
        c: fit.params.get(2).copied(),
        n: fit.n,
        r2: Some(fit.r2),
        mse: fit.mse,
        sse: fit.mse * fit.n as f64,
        iterations: 0,
        converged: true,
        se: None,
    };
    let fx = plot_x_to_si / column_to_si(&fit.x);
    let fy = column_to_si(&fit.y) / plot_y_to_si;
    let n = n.max(2);
    let step = (x_range.end - x_range.start) / (n - 1) as f64;
    let pts: Vec<(f64, f64)> = (0..n)
        .map(|i| x_range.start + step * i as f64)
        .filter(|&x| model != grainbreak_stats::Model::Power || x > 0.0)
        .map(|x| (x, reg.predict(x * fx) * fy))
        .filter(|(_, y)| y.is_finite())
        .collect();
    (pts.len() >= 2).then_some(pts)
}

/// Reduces a curve to at most about `max_points` points for drawing, keeping in each bucket
/// of consecutive samples the minimum and the maximum (in sample order) so that peaks and the
/// drops after them survive; DEM curves have 10^4-10^5 rows, far more than a figure can show
/// and enough to make an SVG tens of megabytes.
pub(crate) fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    if points.len() <= max_points || max_points < 4 {
        return points.to_vec();
    }
    let buckets = max_points / 2;
    let per = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(buckets * 2 + 1);
    for chunk in points.chunks(per) {
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = i;
            }
            if p.1 > chunk[imax].1 {
                imax = i;
            }
        }
        let (a, b) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    if let (Some(last), Some(end)) = (out.last(), points.last()) {
        if last != end {
            out.push(*end);
        }
    }
    out
}

/// Keeps the points with both coordinates finite; returns them and how many were dropped
/// (reported in the caption rather than dropped silently).
pub(crate) fn finite_points<I: IntoIterator<Item = (f64, f64)>>(
    pts: I,
) -> (Vec<(f64, f64)>, usize) {
    let mut dropped = 0;
    let kept = pts
        .into_iter()
        .filter(|(x, y)| {
            let ok = x.is_finite() && y.is_finite();
            if !ok {
                dropped += 1;
            }
            ok
        })
        .collect();
    (kept, dropped)
}

/// Standard text styles.
pub(crate) fn font(px: u32) -> TextStyle<'static> {
    (FONT, px as f64).into_font().color(&BLACK)
}

/// A panel title such as "(a) before breakage", drawn at the top left of `area`, returning
/// the area below it.
pub(crate) fn titled<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    if title.is_empty() {
        return Ok(area.clone());
    }
    area.draw(&Text::new(
        title.to_string(),
        (20, 12),
        font(PANEL_TITLE_PX),
    ))
    .map_err(pe)?;
    let (_, rest) = area.split_vertically(PANEL_TITLE_PX as i32 + 24);
    Ok(rest)
}

/// Tick label: the shortest decimal form of the tick value rounded to 9 decimals, so that
/// ticks read "10", "0.25", "2.7" rather than plotters' default "10.0" or float noise.
pub(crate) fn tick(v: &f64) -> String {
    if !v.is_finite() {
        return String::new();
    }
    let r = (v * 1e9).round() / 1e9;
    let s = format!("{}", if r == 0.0 { 0.0 } else { r });
    if s.contains('e') {
        format!("{v:.2e}")
    } else {
        s
    }
}

/// [`sig`] without trailing zeros ("0.5" rather than "0.500"), for legend values that are
/// inputs rather than measurements.
pub(crate) fn short(v: f64, digits: usize) -> String {
    let s = sig(v, digits);
    if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Formats a number with `sig` significant digits, switching to scientific notation for very
/// large or small magnitudes.
pub(crate) fn sig(v: f64, sig: usize) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-3..=5).contains(&mag) {
        return format!("{:.*e}", sig.saturating_sub(1), v);
    }
    let decimals = (sig as i32 - 1 - mag).max(0) as usize;
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::FitRecord;

    #[test]
    fn fit_curve_converts_units() {
        // F_D = 2.8 - 0.1 d with d in mm, drawn on an mm axis: exact line.
        let f = FitRecord {
            relation: "fd_vs_d_before".into(),
            x: "d_mm".into(),
            y: "fd".into(),
            model: "linear".into(),
            params: vec![2.8, -0.1],
            r2: 0.6,
            mse: 0.01,
            n: 10,
        };
        let c = fit_curve(&f, 1e-3, 1.0, 1.0..2.0, 3).unwrap();
        assert!((c[0].1 - 2.7).abs() < 1e-12 && (c[2].1 - 2.6).abs() < 1e-12);
        // The same relation stored in metres must give the same curve on the mm axis.
        let f_m = FitRecord {
            x: "d_m".into(),
            params: vec![2.8, -100.0],
            ..f.clone()
        };
        let c2 = fit_curve(&f_m, 1e-3, 1.0, 1.0..2.0, 3).unwrap();
        for (a, b) in c.iter().zip(&c2) {
            assert!((a.1 - b.1).abs() < 1e-12);
        }
        // Strength fit in MPa drawn on an MPa axis; exp model a e^(b x).
        let s = FitRecord {
            relation: "strength_vs_fd".into(),
            x: "fd".into(),
            y: "sigma_f_mpa".into(),
            model: "exp".into(),
            params: vec![2.0, 1.0],
            ..f.clone()
        };
        let c3 = fit_curve(&s, 1.0, 1e6, 0.0..1.0, 2).unwrap();
        assert!((c3[1].1 - 2.0 * std::f64::consts::E).abs() < 1e-12);
        // Same fit drawn on a Pa axis is a million times larger.
        let c4 = fit_curve(&s, 1.0, 1.0, 0.0..1.0, 2).unwrap();
        assert!((c4[1].1 - 2e6 * std::f64::consts::E).abs() < 1e-6);
        assert!(fit_curve(
            &FitRecord {
                model: "cubic".into(),
                ..f
            },
            1.0,
            1.0,
            0.0..1.0,
            2
        )
        .is_none());
    }

    #[test]
    fn decimate_keeps_extremes() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| {
                (
                    i as f64,
                    if i == 6_543 {
                        100.0
                    } else {
                        (i as f64 * 0.01).sin()
                    },
                )
            })
            .collect();
        let d = decimate(&pts, 500);
        assert!(d.len() <= 502, "{}", d.len());
        assert!(d.contains(&(6543.0, 100.0)));
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn ranges() {
        let r = padded_range([1.0, 3.0]);
        assert!((r.start - 0.9).abs() < 1e-12 && (r.end - 3.1).abs() < 1e-12);
        let r = padded_range([2.0, 2.0]);
        assert!(r.start < 2.0 && r.end > 2.0);
        assert_eq!(padded_range([f64::NAN]), 0.0..1.0);
        assert_eq!(from_zero_range([1.0, 3.0]).start, 0.0);
        assert_eq!(sig(51.384, 4), "51.38");
        assert_eq!(sig(0.0123456, 3), "0.0123");
        assert_eq!(sig(1.5e-7, 2), "1.5e-7");
        assert_eq!(short(0.5, 3), "0.5");
        assert_eq!(short(0.04, 3), "0.04");
        assert_eq!(short(120.0, 3), "120");
        assert_eq!(tick(&100.0), "100");
        assert_eq!(tick(&0.30000000000000004), "0.3");
        assert_eq!(tick(&-0.0), "0");
    }
}
