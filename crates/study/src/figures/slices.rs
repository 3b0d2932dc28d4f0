//! The segmentation check: a few z-slices of the CT volume with the outline of every
//! segmented grain drawn over them, so a reader can see at a glance whether the labels follow
//! the grains (no merged neighbours, no split grains, no lost grains) before trusting the
//! shape and strength numbers built on them.
//!
//! The runner samples the slices ([`sample_segmentation_slices`]) while it still holds the
//! grey volume and the labels, and stores only them, downsampled, in the study results.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::canvas::{self, cell, pe, Plot, Raster, Table};
use super::text::{self, font};
use super::{Planned, StudyFigureError};
use crate::results::{SegmentationSlices, SliceSample, StudyResults};

/// Depth fractions of the slices shown: the middle and the quartiles. Fixed fractions rather
/// than the slices through the most grains, so the figure shows the scan as it is (a poor top
/// or bottom of the sample included) and is not chosen to look good.
pub const SLICE_FRACTIONS: [f64; 3] = [0.25, 0.5, 0.75];

/// Longest side of a stored slice, pixels: in-plane downsampling by the smallest integer
/// step that brings the slice within it, so the results stay small (3 slices of at most
/// 400 x 400 pixels) for scans of any size.
pub const MAX_SLICE_SIDE: usize = 400;

/// Percentiles of the grey window: robust to the few very dark or bright voxels (rings,
/// metal, air at the edge) that would otherwise set the contrast of the whole slice.
const WINDOW_PERCENTILES: [f64; 2] = [0.01, 0.99];

/// z indices of the slices shown for a volume of `nz` slices: round(f (nz - 1)) for each of
/// [`SLICE_FRACTIONS`], without repeats.
pub fn slice_indices(nz: usize) -> Vec<usize> {
    let mut z: Vec<usize> = SLICE_FRACTIONS
        .iter()
        .map(|f| (f * nz.saturating_sub(1) as f64).round() as usize)
        .collect();
    z.dedup();
    z
}

/// The value of nearest rank q (n - 1) of the finite `values`, or None when none is finite.
fn percentile(values: &mut [f32], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let k = (q * (values.len() - 1) as f64).round() as usize;
    let (_, v, _) = values.select_nth_unstable_by(k, f32::total_cmp);
    Some(*v as f64)
}

/// Maps a grey value through the window [lo, hi] to 0-255; a flat window (a constant
/// slice) maps everything to mid-grey so the outlines stay visible.
fn windowed(v: f64, w: [f64; 2]) -> u8 {
    if !v.is_finite() {
        return 0;
    }
    if w[1] > w[0] {
        ((v - w[0]) / (w[1] - w[0]) * 255.0)
            .round()
            .clamp(0.0, 255.0) as u8
    } else {
        128
    }
}

/// Samples the segmentation check's slices from a grey volume and its labels (both (z, y, x),
/// C order, of `shape`): the z-slices of [`slice_indices`], downsampled in-plane by the step
/// of [`MAX_SLICE_SIDE`]. A pixel's grey value is the mean of its step x step voxels (no
/// aliasing of noise) mapped through the 1st-99th percentile window of the chosen slices'
/// voxels (one window for all, so the slices compare); its label is that of the block's
/// centre voxel (labels cannot be averaged). None when the arrays do not match `shape`.
pub fn sample_segmentation_slices(
    grey: &[f32],
    labels: &[u32],
    shape: [usize; 3],
    spacing_m: [f64; 3],
) -> Option<SegmentationSlices> {
    let [nz, ny, nx] = shape;
    let n = nz.checked_mul(ny)?.checked_mul(nx)?;
    if n == 0 || grey.len() != n || labels.len() != n {
        return None;
    }
    let zs = slice_indices(nz);
    let plane = ny * nx;
    let mut pooled: Vec<f32> = zs
        .iter()
        .flat_map(|&z| grey[z * plane..(z + 1) * plane].iter().copied())
        .filter(|v| v.is_finite())
        .collect();
    let window = match (
        percentile(&mut pooled, WINDOW_PERCENTILES[0]),
        percentile(&mut pooled, WINDOW_PERCENTILES[1]),
    ) {
        (Some(lo), Some(hi)) => [lo, hi],
        _ => [0.0, 0.0],
    };
    let step = ny.max(nx).div_ceil(MAX_SLICE_SIDE).max(1);
    let (h, w) = (ny.div_ceil(step), nx.div_ceil(step));
    let slices = zs
        .iter()
        .map(|&z| {
            let g = &grey[z * plane..(z + 1) * plane];
            let l = &labels[z * plane..(z + 1) * plane];
            let mut out_g = Vec::with_capacity(h * w);
            let mut out_l = Vec::with_capacity(h * w);
            for by in 0..h {
                let (y0, y1) = (by * step, ((by + 1) * step).min(ny));
                for bx in 0..w {
                    let (x0, x1) = (bx * step, ((bx + 1) * step).min(nx));
                    let (mut s, mut k) = (0.0f64, 0usize);
                    for y in y0..y1 {
                        for v in &g[y * nx + x0..y * nx + x1] {
                            if v.is_finite() {
                                s += *v as f64;
                                k += 1;
                            }
                        }
                    }
                    out_g.push(if k == 0 {
                        0
                    } else {
                        windowed(s / k as f64, window)
                    });
                    let (cy, cx) = ((y0 + step / 2).min(ny - 1), (x0 + step / 2).min(nx - 1));
                    out_l.push(l[cy * nx + cx]);
                }
            }
            SliceSample {
                z,
                height: h,
                width: w,
                grey: out_g,
                labels: out_l,
            }
        })
        .collect();
    Some(SegmentationSlices {
        volume_shape: shape,
        spacing_m,
        step,
        grey_window: window,
        slices,
    })
}

/// Outline colour of a label: fully saturated (HSL lightness 1/2, so one channel is 255 and
/// one 0, never a grey of the slice), hues spaced by the golden ratio so that neighbouring
/// labels differ.
pub fn label_colour(label: u32) -> [u8; 3] {
    let h = (label as f64 * 0.618_033_988_749_895).fract();
    let c = HSLColor(h, 1.0, 0.5).to_backend_color().rgb;
    [c.0, c.1, c.2]
}

/// Outline pixels of a label image: a labelled pixel with a 4-neighbour of another label or
/// of background. Two touching grains thus get two outlines side by side, one in each colour,
/// which shows where the segmentation split them. The image edge is no boundary: a grain
/// cut by it stays open there.
pub fn outline(labels: &[u32], width: usize, height: usize) -> Vec<bool> {
    let mut o = vec![false; labels.len()];
    for y in 0..height {
        for x in 0..width {
            let l = labels[y * width + x];
            if l == 0 {
                continue;
            }
            let differs = |yy: usize, xx: usize| labels[yy * width + xx] != l;
            o[y * width + x] = (x > 0 && differs(y, x - 1))
                || (x + 1 < width && differs(y, x + 1))
                || (y > 0 && differs(y - 1, x))
                || (y + 1 < height && differs(y + 1, x));
        }
    }
    o
}

/// Per-slice numbers of the figure, from the pixels drawn.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct SliceStats {
    pub n_labels: usize,
    pub foreground_fraction: f64,
    pub outline_pixels: usize,
}

fn stats(s: &SliceSample, o: &[bool]) -> SliceStats {
    let labels: std::collections::BTreeSet<u32> =
        s.labels.iter().copied().filter(|&l| l != 0).collect();
    let fg = s.labels.iter().filter(|&&l| l != 0).count();
    SliceStats {
        n_labels: labels.len(),
        foreground_fraction: fg as f64 / s.labels.len().max(1) as f64,
        outline_pixels: o.iter().filter(|&&b| b).count(),
    }
}

/// Screen size of the longest slice side, pixels; slices are scaled by a whole number where
/// they fit it at least twice, so each slice pixel is k x k screen pixels.
const TARGET_PX: usize = 560;
const MARGIN: i32 = 30;
const TOP: i32 = 96;
const BOTTOM: i32 = 140;
const TEXT_PX: u32 = canvas::TICK_PX;

pub(crate) struct SlicePanel {
    pub(crate) lines: [String; 2],
    pub(crate) raster: Raster,
    pub(crate) bar_px: i32,
    pub(crate) bar_label: String,
}

pub struct SlicesPlot {
    pub(crate) panels: Vec<SlicePanel>,
    pub(crate) footer: String,
    pub(crate) size: (u32, u32),
    pub(crate) table: Table,
}

impl Plot for SlicesPlot {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn rasters(&self) -> Vec<Raster> {
        self.panels.iter().map(|p| p.raster.clone()).collect()
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        for p in &self.panels {
            let r = &p.raster;
            for (i, l) in p.lines.iter().enumerate() {
                root.draw(&Text::new(
                    l.clone(),
                    (r.left, 14 + 34 * i as i32),
                    font(TEXT_PX),
                ))
                .map_err(pe)?;
            }
            let (x1, y1) = (r.left + r.screen_w as i32, r.top + r.screen_h as i32);
            root.draw(&Rectangle::new(
                [(r.left - 1, r.top - 1), (x1, y1)],
                RGBColor(120, 120, 120).stroke_width(1),
            ))
            .map_err(pe)?;
            let yb = y1 + 22;
            root.draw(&Rectangle::new(
                [(r.left, yb), (r.left + p.bar_px, yb + 10)],
                BLACK.filled(),
            ))
            .map_err(pe)?;
            root.draw(&Text::new(
                p.bar_label.clone(),
                (r.left + p.bar_px + 14, yb - 8),
                font(TEXT_PX),
            ))
            .map_err(pe)?;
        }
        root.draw(&Text::new(
            self.footer.clone(),
            (MARGIN, self.size.1 as i32 - 44),
            font(canvas::LEGEND_PX),
        ))
        .map_err(pe)?;
        Ok(())
    }

    fn table(&self) -> Table {
        self.table.clone()
    }
}

fn check(s: &SegmentationSlices) -> Result<(), String> {
    if s.slices.is_empty() {
        return Err("no slice".into());
    }
    if s.step == 0 || !s.spacing_m.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(format!(
            "step {} and voxel size {:?} m must be positive",
            s.step, s.spacing_m
        ));
    }
    for sl in &s.slices {
        let n = sl.width * sl.height;
        if n == 0 || sl.grey.len() != n || sl.labels.len() != n {
            return Err(format!(
                "slice z = {}: {} x {} pixels but {} grey values and {} labels",
                sl.z,
                sl.height,
                sl.width,
                sl.grey.len(),
                sl.labels.len()
            ));
        }
    }
    Ok(())
}

/// Micrometres for the caption and footer: "20 µm", "12.5 µm".
fn um(v_m: f64) -> String {
    format!("{} µm", text::short(v_m * 1e6, 4))
}

/// The segmentation check figure: the stored slices side by side at the same scale, each with
/// the label outlines over the windowed grey values and a scale bar in mm. Skipped when the
/// results hold no slices (label or mesh input); inconsistent slice data are an error.
pub fn segmentation_figure(
    r: &StudyResults,
) -> Result<Option<Planned<SlicesPlot>>, StudyFigureError> {
    const ID: &str = "segmentation_slices";
    let Some(seg) = &r.segmentation else {
        return Ok(None);
    };
    check(seg).map_err(|reason| StudyFigureError::Data {
        figure: ID.into(),
        reason,
    })?;
    let [dz, dy, dx] = seg.spacing_m;
    let step = seg.step as f64;
    let max_w = seg.slices.iter().map(|s| s.width).max().unwrap_or(1);
    let max_h = seg.slices.iter().map(|s| s.height).max().unwrap_or(1);
    // Screen pixels per slice pixel along x; y follows the voxel aspect ratio dy / dx.
    let long = max_w.max((max_h as f64 * dy / dx).ceil() as usize).max(1);
    let k = if long * 2 <= TARGET_PX {
        (TARGET_PX / long) as f64
    } else {
        TARGET_PX as f64 / long as f64
    };
    let screen = |s: &SliceSample| {
        (
            ((s.width as f64 * k).round() as u32).max(1),
            ((s.height as f64 * k * dy / dx).round() as u32).max(1),
        )
    };
    let panel_w = (max_w as f64 * k).round() as i32 + 2 * MARGIN;
    let panel_h = (max_h as f64 * k * dy / dx).round() as i32;
    let width_mm = max_w as f64 * step * dx * 1e3;
    let bar_mm = super::rendering::scale_bar_mm(width_mm);
    let letters = "abcdefghijklmnopqrstuvwxyz";
    let nz = seg.volume_shape[0];
    let mut table = Table::new(&[
        "slice",
        "z",
        "z_mm",
        "n_labels_in_slice",
        "foreground_fraction",
        "outline_pixels",
        "png_left_px",
        "png_top_px",
        "png_width_px",
        "png_height_px",
        "slice_width_px",
        "slice_height_px",
    ]);
    let mut panels = Vec::new();
    let mut counts = Vec::new();
    for (i, s) in seg.slices.iter().enumerate() {
        let o = outline(&s.labels, s.width, s.height);
        let st = stats(s, &o);
        let mut rgb = Vec::with_capacity(3 * s.grey.len());
        for ((g, l), is_o) in s.grey.iter().zip(&s.labels).zip(&o) {
            if *is_o {
                rgb.extend_from_slice(&label_colour(*l));
            } else {
                rgb.extend_from_slice(&[*g; 3]);
            }
        }
        let (sw, sh) = screen(s);
        let left = i as i32 * panel_w + MARGIN + (panel_w - 2 * MARGIN - sw as i32) / 2;
        let raster = Raster {
            left,
            top: TOP,
            screen_w: sw,
            screen_h: sh,
            width: s.width as u32,
            height: s.height as u32,
            rgb,
        };
        let letter = letters.chars().nth(i % 26).unwrap_or('x');
        let z_mm = s.z as f64 * dz * 1e3;
        panels.push(SlicePanel {
            lines: [
                format!(
                    "({letter}) slice z = {}, {} mm deep",
                    s.z,
                    text::sig(z_mm, 3)
                ),
                format!(
                    "{} grain{}, {} % foreground",
                    st.n_labels,
                    if st.n_labels == 1 { "" } else { "s" },
                    text::short(100.0 * st.foreground_fraction, 3)
                ),
            ],
            bar_px: (bar_mm * 1e-3 / (step * dx) * sw as f64 / s.width as f64).round() as i32,
            bar_label: format!("{} mm", text::short(bar_mm, 2)),
            raster: raster.clone(),
        });
        table.rows.push(vec![
            letter.to_string(),
            s.z.to_string(),
            cell(z_mm),
            st.n_labels.to_string(),
            cell(st.foreground_fraction),
            st.outline_pixels.to_string(),
            raster.left.to_string(),
            raster.top.to_string(),
            raster.screen_w.to_string(),
            raster.screen_h.to_string(),
            s.width.to_string(),
            s.height.to_string(),
        ]);
        counts.push((s.z, st.n_labels));
    }
    let w = seg.grey_window;
    let voxel = if dz == dy && dy == dx {
        um(dx)
    } else {
        format!("{} x {} x {} (z, y, x)", um(dz), um(dy), um(dx))
    };
    let pixel = if seg.step == 1 {
        "one pixel per voxel".to_string()
    } else {
        format!("one pixel = {0} × {0} voxels", seg.step)
    };
    let footer = format!(
        "Voxel size {voxel}; {pixel}; grey window (1st–99th percentile) {} – {}; \
         outlines: boundary pixels of each label, one colour per label",
        text::sig(w[0], 4),
        text::sig(w[1], 4)
    );
    let zs: Vec<String> = counts.iter().map(|c| c.0.to_string()).collect();
    let ns: Vec<String> = counts.iter().map(|c| c.1.to_string()).collect();
    let down = if seg.step == 1 {
        String::new()
    } else {
        format!(
            " Slices downsampled by {0} in-plane (grey: mean of each {0} × {0} block; label: \
             its centre voxel's).",
            seg.step
        )
    };
    let caption = format!(
        "Segmentation check: z-slices {} (counted from 0) of the {nz}-slice CT volume (at 25, 50 \
         and 75 % of its depth) with the outline of every segmented grain drawn over them ({} labels in the \
         slices). An outline is a label's boundary pixels (those with a 4-neighbour of another \
         label or of background), one colour per label: where two grains touch, two outlines of \
         different colours meet; a merge shows as one outline around two grains, a split as a \
         line through one. Grey values windowed to the 1st–99th percentile of the slices' voxels \
         ({} – {} grey units); voxel size {voxel}; scale bars in mm.{down}",
        zs.join(", "),
        ns.join(", "),
        text::sig(w[0], 4),
        text::sig(w[1], 4),
    );
    let n = seg.slices.len() as i32;
    Ok(Some(Planned {
        id: ID,
        title: "Segmentation check: CT slices with the grain outlines".into(),
        caption,
        plot: SlicesPlot {
            panels,
            footer,
            size: ((n * panel_w) as u32, (TOP + panel_h + BOTTOM) as u32),
            table,
        },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slice_indices_are_the_quartiles() {
        assert_eq!(slice_indices(96), vec![24, 48, 71]);
        assert_eq!(slice_indices(5), vec![1, 2, 3]);
        assert_eq!(slice_indices(2), vec![0, 1]);
        assert_eq!(slice_indices(1), vec![0]);
    }

    #[test]
    fn sampling_averages_grey_and_takes_centre_labels() {
        // 5 slices of 2 x 802: step 3 (802 / 400 rounded up), 1 x 268 pixels per slice.
        let shape = [5, 2, 802];
        let n = 5 * 2 * 802;
        let grey: Vec<f32> = (0..n).map(|i| (i % 802) as f32).collect();
        let mut labels = vec![0u32; n];
        // Slice z = 2 (round(0.5 * 4)): voxel (y = 1, x = 4) is the centre of block 1.
        labels[2 * 2 * 802 + 802 + 4] = 7;
        labels[2 * 2 * 802 + 802 + 3] = 9; // not a centre: not sampled
        let s = sample_segmentation_slices(&grey, &labels, shape, [1e-5; 3]).unwrap();
        assert_eq!(s.step, 3);
        assert_eq!(
            s.slices.iter().map(|s| s.z).collect::<Vec<_>>(),
            vec![1, 2, 3]
        );
        let sl = &s.slices[1];
        assert_eq!((sl.height, sl.width), (1, 268));
        assert_eq!(sl.labels[1], 7);
        assert_eq!(sl.labels.iter().filter(|&&l| l != 0).count(), 1);
        // Window: nearest-rank 1st and 99th percentiles of x = 0..801 (each value 6 times).
        assert_eq!(s.grey_window, [8.0, 793.0]);
        // Pixel 10 averages x = 30, 31, 32 -> 31 -> (31 - 8) / 785 * 255 = 7.47 -> 7.
        assert_eq!(sl.grey[10], 7);
        // The last block holds x = 801 only and is clamped to white.
        assert_eq!(sl.grey[267], 255);
        assert!(sample_segmentation_slices(&grey, &labels[1..], shape, [1e-5; 3]).is_none());
    }

    #[test]
    fn outlines_are_label_boundaries() {
        // 0 0 0 0 0
        // 0 1 1 2 0
        // 0 1 1 2 0
        // 0 1 1 2 0
        let l = [
            0, 0, 0, 0, 0, 0, 1, 1, 2, 0, 0, 1, 1, 2, 0, 0, 1, 1, 2, 0u32,
        ];
        let o = outline(&l, 5, 4);
        let want = [0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 1, 1, 0, 0, 1, 1, 1, 0];
        assert_eq!(o, want.iter().map(|&b| b == 1).collect::<Vec<_>>());
        // A 3 x 3 grain has exactly one interior pixel; the image edge is no boundary.
        let big = vec![1u32; 9];
        assert!(outline(&big, 3, 3).iter().all(|b| !b));
        let mut g = vec![0u32; 25];
        for y in 1..4 {
            for x in 1..4 {
                g[y * 5 + x] = 3;
            }
        }
        let o = outline(&g, 5, 5);
        assert_eq!(o.iter().filter(|&&b| b).count(), 8);
        assert!(!o[12]);
    }

    #[test]
    fn label_colours_are_never_grey() {
        for l in 1..500 {
            let c = label_colour(l);
            let (mx, mn) = (*c.iter().max().unwrap(), *c.iter().min().unwrap());
            assert!(mx as i32 - mn as i32 >= 250, "{l}: {c:?}");
        }
        assert_ne!(label_colour(1), label_colour(2));
    }
}
