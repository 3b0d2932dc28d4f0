//! Text on figures: the standard styles, rich text with sub- and superscripts, axis titles,
//! the warning band, titled panels and the number formats of ticks and tables.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use std::ops::Range;

use super::canvas::{pe, AXIS_DESC_PX, FONT, PANEL_TITLE_PX};

/// Standard text styles.
pub(crate) fn font(px: u32) -> TextStyle<'static> {
    (FONT, px as f64).into_font().color(&BLACK)
}

/// Subscript size and baseline drop as fractions of the base text size (the usual
/// typographic subscript: about 70 % of the size, lowered by about a fifth of it).
const SUB_SCALE: f64 = 0.7;
const SUB_DROP: f64 = 0.18;

/// Splits a label into (text, is_subscript) runs at `_{...}` markers: "σ_{f} (MPa)" is
/// [("σ", false), ("f", true), (" (MPa)", false)]. An unclosed marker is kept as text.
pub(crate) fn rich_runs(s: &str) -> Vec<(String, bool)> {
    let mut runs = Vec::new();
    let mut rest = s;
    while let Some(i) = rest.find("_{") {
        let Some(j) = rest[i + 2..].find('}') else {
            break;
        };
        if i > 0 {
            runs.push((rest[..i].to_string(), false));
        }
        runs.push((rest[i + 2..i + 2 + j].to_string(), true));
        rest = &rest[i + 3 + j..];
    }
    if !rest.is_empty() {
        runs.push((rest.to_string(), false));
    }
    runs
}

/// Draws `text` with `_{...}` subscripts centred on `at` along its reading direction, with
/// `vpos` placing it across (as plotters places one text element), upright or rotated by
/// 270 degrees (reading upwards, as a y-axis title).
///
/// plotters draws one font size per text element and has no markup, and neither Unicode nor
/// the fonts have subscript forms of most letters (no subscript f or D), so each subscript
/// is its own smaller element, lowered. The run before the first subscript is anchored by its
/// end and the subscript by its start at the same point, so they touch in the SVG whatever
/// font the viewer substitutes for "sans-serif"; only the short runs after a subscript are
/// placed by the embedded font's widths.
pub(crate) fn draw_rich_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    at: (i32, i32),
    size_px: u32,
    vpos: VPos,
    rotated: bool,
) -> Result<(), String> {
    let runs = rich_runs(text);
    let sub_px = ((size_px as f64) * SUB_SCALE).round() as u32;
    let style = |sub: bool, h: HPos| {
        let st = font(if sub { sub_px } else { size_px }).pos(Pos::new(h, vpos));
        if rotated {
            st.transform(FontTransform::Rotate270)
        } else {
            st
        }
    };
    // Reading-frame offset (u along the text, v downwards) to screen: Rotate270 maps the
    // text's (u, v) to (v, -u), as plotters' and SVG's rotation do.
    let place = |u: i32, v: i32| {
        if rotated {
            (at.0 + v, at.1 - u)
        } else {
            (at.0 + u, at.1 + v)
        }
    };
    let Some(first_sub) = runs.iter().position(|r| r.1) else {
        return area
            .draw_text(text, &style(false, HPos::Center), at)
            .map_err(pe);
    };
    let width = |t: &str, sub: bool| -> Result<i32, String> {
        area.estimate_text_size(t, &font(if sub { sub_px } else { size_px }))
            .map(|(w, _)| w as i32)
            .map_err(pe)
    };
    let mut widths = Vec::with_capacity(runs.len());
    for (t, sub) in &runs {
        widths.push(width(t, *sub)?);
    }
    let total: i32 = widths.iter().sum();
    // A subscript's anchor, lowered so that its baseline lies SUB_DROP below the base
    // line's. The two backends put the baseline of a `vpos`-anchored element at different
    // fractions of its size (bitmap: 0.5 from the top, 0.31 above the bottom; SVG via dy:
    // 0.61 from the top, 0.22 above the bottom), so the size difference is compensated by
    // their mean; the residual is under 1 px at 30 px text.
    let (s_base, s_sub) = (size_px as f64, sub_px as f64);
    let baseline_frac = match vpos {
        VPos::Top => 0.556,
        VPos::Center => 0.16,
        VPos::Bottom => -0.263,
    };
    let dv = (SUB_DROP * s_base + baseline_frac * (s_base - s_sub)).round() as i32;
    // SVG drops the leading and trailing spaces of a text element, so spaces at a run's
    // joint are not drawn but turned into an offset of their width.
    let mut u = -total / 2 + widths[..first_sub].iter().sum::<i32>();
    if first_sub > 0 {
        let head: String = runs[..first_sub].iter().map(|r| r.0.as_str()).collect();
        let trimmed = head.trim_end();
        let gap = width(&head[trimmed.len()..], false)?;
        area.draw_text(trimmed, &style(false, HPos::Right), place(u - gap, 0))
            .map_err(pe)?;
    }
    for ((t, sub), w) in runs.iter().zip(&widths).skip(first_sub) {
        let v = if *sub { dv } else { 0 };
        let trimmed = t.trim_start();
        let lead = width(&t[..t.len() - trimmed.len()], *sub)?;
        area.draw_text(trimmed, &style(*sub, HPos::Left), place(u + lead, v))
            .map_err(pe)?;
        u += w;
    }
    Ok(())
}

/// Draws the axis titles of a chart built on `area` with the given label-area sizes, where
/// plotters' `x_desc` / `y_desc` would put them (x: centred under the axis at the bottom of
/// its label area; y: rotated, centred beside the axis at the left edge of its label area),
/// but with `_{...}` subscripts (see [`draw_rich_text`]).
pub(crate) fn axis_titles<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    plotting: (Range<i32>, Range<i32>),
    x_title: &str,
    x_label_area: u32,
    y_title: &str,
    y_label_area: u32,
) -> Result<(), String> {
    let (bx, by) = area.get_base_pixel();
    let (px, py) = plotting;
    draw_rich_text(
        area,
        x_title,
        (
            (px.start + px.end) / 2 - bx,
            py.end + x_label_area as i32 - by,
        ),
        AXIS_DESC_PX,
        VPos::Bottom,
        false,
    )?;
    draw_rich_text(
        area,
        y_title,
        (
            px.start - y_label_area as i32 - bx,
            (py.start + py.end) / 2 - by,
        ),
        AXIS_DESC_PX,
        VPos::Top,
        true,
    )
}

/// Text size and colour of warnings (fits withheld): dark red, as large as legend text.
pub(crate) const WARN_PX: u32 = 22;
pub(crate) const WARN: RGBColor = RGBColor(170, 30, 0);

/// Height of a warning band holding `lines` lines (0 when there are none).
pub(crate) fn warning_band_px(lines: usize) -> u32 {
    if lines == 0 {
        0
    } else {
        12 + lines as u32 * (WARN_PX + 10)
    }
}

/// Draws `lines` in a band at the bottom of `area`, below the axes, and returns the area
/// above it: a warning there can hide neither data nor legend.
pub(crate) fn warning_band<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lines: &[String],
    band_px: u32,
) -> Result<DrawingArea<DB, Shift>, String> {
    if band_px == 0 {
        return Ok(area.clone());
    }
    let (_, h) = area.dim_in_pixel();
    let (top, band) = area.split_vertically(h.saturating_sub(band_px));
    for (i, l) in lines.iter().enumerate() {
        band.draw(&Text::new(
            l.clone(),
            (30, 4 + i as i32 * (WARN_PX as i32 + 10)),
            font(WARN_PX).color(&WARN),
        ))
        .map_err(pe)?;
    }
    Ok(top)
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
