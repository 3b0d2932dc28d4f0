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
    /// The data drawn, one row per plotted point (or bar, or block), for `<id>.csv`.
    fn table(&self) -> Table;
    /// Images laid under the drawing (CT slices). plotters' SVG backend draws a bitmap as one
    /// `<rect>` per pixel, so [`write_plot`] places them itself: painted into the PNG's buffer
    /// and embedded in the SVG as PNG `<image>` elements, both before `draw`.
    fn rasters(&self) -> Vec<Raster> {
        Vec::new()
    }
}

/// An RGB image of `width` x `height` pixels (row-major) shown nearest-neighbour in the
/// canvas rectangle at (`left`, `top`) of `screen_w` x `screen_h` pixels.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Raster {
    pub left: i32,
    pub top: i32,
    pub screen_w: u32,
    pub screen_h: u32,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Raster {
    /// Paints the raster into an RGB buffer of `w` x `h` pixels, clipped to it. Screen pixel
    /// i takes source pixel floor((i + 1/2) width / screen_w): with an integer scale every
    /// source pixel becomes exactly k x k screen pixels.
    fn paint(&self, buf: &mut [u8], w: u32, h: u32) {
        if self.width == 0 || self.height == 0 || self.screen_w == 0 || self.screen_h == 0 {
            return;
        }
        for j in 0..self.screen_h {
            let y = self.top + j as i32;
            if y < 0 || y >= h as i32 {
                continue;
            }
            let sy =
                ((2 * j as u64 + 1) * self.height as u64 / (2 * self.screen_h as u64)) as usize;
            for i in 0..self.screen_w {
                let x = self.left + i as i32;
                if x < 0 || x >= w as i32 {
                    continue;
                }
                let sx =
                    ((2 * i as u64 + 1) * self.width as u64 / (2 * self.screen_w as u64)) as usize;
                let s = 3 * (sy * self.width as usize + sx);
                let d = 3 * (y as usize * w as usize + x as usize);
                buf[d..d + 3].copy_from_slice(&self.rgb[s..s + 3]);
            }
        }
    }

    /// The raster as an SVG `<image>` holding it as a PNG at its own resolution, scaled by
    /// the viewer without smoothing (`image-rendering: pixelated`), as in the PNG figure.
    fn svg_element(&self) -> Result<String, String> {
        use base64::Engine as _;
        let img = image::RgbImage::from_raw(self.width, self.height, self.rgb.clone())
            .ok_or_else(|| "raster buffer has the wrong length".to_string())?;
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| format!("PNG encoding of a raster: {e}"))?;
        Ok(format!(
            "<image x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" preserveAspectRatio=\"none\" \
             style=\"image-rendering:pixelated;image-rendering:crisp-edges\" \
             href=\"data:image/png;base64,{}\"/>\n",
            self.left,
            self.top,
            self.screen_w,
            self.screen_h,
            base64::engine::general_purpose::STANDARD.encode(&png)
        ))
    }
}

/// Puts `elements` into plotters' SVG right after its first element, the white background
/// `<rect>` that `write_plot` fills first, so they lie above it and below everything drawn.
fn insert_after_background(svg: &mut String, elements: &str) -> Result<(), String> {
    let at = svg
        .find("<rect")
        .and_then(|i| svg[i..].find("/>").map(|j| i + j + 2))
        .ok_or_else(|| "SVG without a background rectangle".to_string())?;
    let at = if svg[at..].starts_with('\n') {
        at + 1
    } else {
        at
    };
    svg.insert_str(at, elements);
    Ok(())
}

/// A figure's data as a CSV table. Column names carry their unit as a suffix (`d_mm`,
/// `sigma_f_mpa`, `force_n`; none for dimensionless `fd`, `ei`, `p_s`), the project's
/// column-name rule, so the file reads without the figure.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub(crate) fn new(header: &[&str]) -> Table {
        Table {
            header: header.iter().map(|h| h.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    pub(crate) fn to_csv(&self) -> Result<Vec<u8>, String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(&self.header).map_err(pe)?;
        for r in &self.rows {
            if r.len() != self.header.len() {
                return Err(format!(
                    "CSV row of {} cells under {} columns",
                    r.len(),
                    self.header.len()
                ));
            }
            w.write_record(r).map_err(pe)?;
        }
        w.into_inner().map_err(pe)
    }
}

/// A number for a CSV cell: the shortest decimal that reads back as the same f64, so the file
/// holds exactly the plotted value; in exponent form for magnitudes below 1e-4 or from 1e15
/// on, where plain decimals run to dozens of digits; empty for a non-finite value (no such
/// point is drawn).
pub(crate) fn cell(v: f64) -> String {
    if !v.is_finite() {
        String::new()
    } else if v != 0.0 && !(1e-4..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Fewest points a fitted curve is drawn for. Below it a two- or three-parameter fit has at
/// most two residual degrees of freedom: its R² says little and a drawn curve would suggest a
/// relation the points cannot show. The curve is left out and the figure says so in its
/// warning band (and the caption), rather than drawn dashed, so that no figure can be read
/// as showing a fit it does not support.
pub(crate) const MIN_FIT_POINTS: usize = 5;

/// The warning for fits withheld under [`MIN_FIT_POINTS`]: "`what` fit not drawn: n = 3 < 5".
pub(crate) fn fit_withheld(what: &str, n: usize) -> String {
    let what = if what.is_empty() {
        String::new()
    } else {
        format!("{what} ")
    };
    format!("Warning: {what}fit not drawn: n = {n} < {MIN_FIT_POINTS}")
}

/// Maps any plotters error to its message (the figure id is attached by the caller).
pub(crate) fn pe<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws `plot` twice, to `<out_dir>/<id>.png` and `<out_dir>/<id>.svg`, and writes its data
/// to `<out_dir>/<id>.csv`, each atomically (temporary file in the same folder, then rename).
/// Returns (png, svg); the CSV path is the same stem (see [`super::Figure::csv`]).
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

    let rasters = plot.rasters();
    // White, then the rasters, then the drawing: the buffer starts white, so no fill.
    let mut rgb = vec![255u8; (w as usize) * (h as usize) * 3];
    for r in &rasters {
        if r.rgb.len() != 3 * r.width as usize * r.height as usize {
            return Err(perr("raster buffer has the wrong length".into()));
        }
        r.paint(&mut rgb, w, h);
    }
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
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
    if !rasters.is_empty() {
        let mut images = String::new();
        for r in &rasters {
            images.push_str(&r.svg_element().map_err(perr)?);
        }
        insert_after_background(&mut svg, &images).map_err(perr)?;
    }

    let csv = plot.table().to_csv().map_err(perr)?;

    let png_path = out_dir.join(format!("{id}.png"));
    let svg_path = out_dir.join(format!("{id}.svg"));
    let csv_path = out_dir.join(format!("{id}.csv"));
    grainbreak_volume::atomic::write_atomic_bytes(&csv_path, &csv).map_err(|source| {
        StudyFigureError::Write {
            path: csv_path.clone(),
            source,
        }
    })?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figures::text::{rich_runs, short, sig, tick};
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
    fn rich_runs_split_subscripts() {
        let r = |s: &str| rich_runs(s);
        assert_eq!(
            r("Crushing strength σ_{f} (MPa)"),
            vec![
                ("Crushing strength σ".to_string(), false),
                ("f".to_string(), true),
                (" (MPa)".to_string(), false)
            ]
        );
        assert_eq!(
            r("F_{D}"),
            vec![("F".to_string(), false), ("D".to_string(), true)]
        );
        assert_eq!(
            r("a_{1}b_{2}"),
            vec![
                ("a".to_string(), false),
                ("1".to_string(), true),
                ("b".to_string(), false),
                ("2".to_string(), true)
            ]
        );
        // No marker, or an unclosed one: plain text.
        assert_eq!(r("Force (N)"), vec![("Force (N)".to_string(), false)]);
        assert_eq!(r("x_{1"), vec![("x_{1".to_string(), false)]);
    }

    #[test]
    fn csv_cells_read_back_exactly() {
        for v in [
            0.0,
            1.5,
            -2.25,
            0.1 + 0.2,
            2.710_505_431_213_761e-20,
            123456.789,
            1e300,
        ] {
            assert_eq!(cell(v).parse::<f64>().unwrap(), v, "{v}");
        }
        assert_eq!(cell(0.5), "0.5");
        assert_eq!(cell(2.5e-5), "2.5e-5");
        assert_eq!(cell(f64::NAN), "");
        let mut t = Table::new(&["curve", "force_n"]);
        t.rows.push(vec!["v = 0.5 m/s, a".into(), cell(3.0)]);
        assert_eq!(
            String::from_utf8(t.to_csv().unwrap()).unwrap(),
            "curve,force_n\n\"v = 0.5 m/s, a\",3\n"
        );
        t.rows.push(vec!["short".into()]);
        assert!(t.to_csv().is_err());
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
