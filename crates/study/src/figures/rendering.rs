//! Rendering of one grain's blocks before and after breakage with each fragment in its own
//! colour (paper Fig. 10).
//!
//! A small software renderer rather than a 3D library: orthographic projection from an
//! oblique view with the loading axis z vertical, back faces culled (blocks are convex
//! polyhedra, so a face whose outward normal points away from the viewer is hidden), the
//! remaining faces drawn far to near (painter's algorithm on the mean face depth) with Lambert
//! shading. That is exact within a convex block and a good approximation between blocks of
//! similar size, and it writes plain polygons that both the PNG and the SVG backend draw.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::canvas::{self, cell, pe, Plot, Table};
use super::text::{self, font};
use super::{Planned, StudyFigureError};
use crate::results::{BreakageRendering, StudyResults};

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn norm(a: V3) -> V3 {
    let l = dot(a, a).sqrt();
    if l > 0.0 {
        [a[0] / l, a[1] / l, a[2] / l]
    } else {
        a
    }
}

/// The view: unit vectors of the screen's right and up directions and the direction towards
/// the camera. Azimuth -35 deg, elevation 20 deg: the grain seen slightly from above with the
/// platens' axis vertical, as in the paper's figure.
#[derive(Clone, Copy)]
pub(crate) struct View {
    right: V3,
    up: V3,
    to_camera: V3,
    light: V3,
}

impl View {
    pub(crate) fn oblique() -> View {
        let (az, el) = ((-35f64).to_radians(), 20f64.to_radians());
        let c = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        // right x up = to_camera: a right-handed screen frame, so the image is not mirrored.
        let right = norm([-c[1], c[0], 0.0]);
        let up = norm([-c[2] * c[0], -c[2] * c[1], c[0] * c[0] + c[1] * c[1]]);
        // Light from the viewer's upper left, the usual convention for reading relief.
        let light = norm([
            0.8 * c[0] + 0.5 * up[0] - 0.3 * right[0],
            0.8 * c[1] + 0.5 * up[1] - 0.3 * right[1],
            0.8 * c[2] + 0.5 * up[2] - 0.3 * right[2],
        ]);
        View {
            right,
            up,
            to_camera: c,
            light,
        }
    }
}

/// One visible face projected to the screen plane (metres, y up), its depth and shade.
#[derive(Clone, Debug)]
pub(crate) struct ScreenFace {
    pub pts: Vec<(f64, f64)>,
    pub depth: f64,
    /// Lambert factor in [AMBIENT, 1].
    pub shade: f64,
    pub block: usize,
}

/// Ambient share of the shade: faces turned from the light stay readable in their colour.
const AMBIENT: f64 = 0.45;

/// Newell's normal of a planar polygon (robust for any vertex count and slightly non-planar
/// input).
fn newell(face: &[V3]) -> V3 {
    let mut n = [0.0; 3];
    for i in 0..face.len() {
        let a = face[i];
        let b = face[(i + 1) % face.len()];
        n[0] += (a[1] - b[1]) * (a[2] + b[2]);
        n[1] += (a[2] - b[2]) * (a[0] + b[0]);
        n[2] += (a[0] - b[0]) * (a[1] + b[1]);
    }
    n
}

/// Projects the visible faces of `blocks` and sorts them far to near. Errors on non-finite
/// coordinates (a block that flew off to infinity should not be drawn as if it were fine).
pub(crate) fn project(blocks: &[Vec<Vec<V3>>], view: View) -> Result<Vec<ScreenFace>, String> {
    let mut out = Vec::new();
    for (bi, block) in blocks.iter().enumerate() {
        let (mut c, mut k) = ([0.0; 3], 0usize);
        for f in block {
            for p in f {
                if !p.iter().all(|v| v.is_finite()) {
                    return Err(format!("block {bi} has a non-finite vertex {p:?}"));
                }
                c = [c[0] + p[0], c[1] + p[1], c[2] + p[2]];
                k += 1;
            }
        }
        if k == 0 {
            continue;
        }
        let c = [c[0] / k as f64, c[1] / k as f64, c[2] / k as f64];
        for f in block.iter().filter(|f| f.len() >= 3) {
            let mut n = newell(f);
            let len = dot(n, n).sqrt();
            if len.is_nan() || len <= 0.0 {
                continue; // degenerate sliver
            }
            let fc = f
                .iter()
                .fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
            let fc = [
                fc[0] / f.len() as f64,
                fc[1] / f.len() as f64,
                fc[2] / f.len() as f64,
            ];
            n = [n[0] / len, n[1] / len, n[2] / len];
            // Outward: away from the block's centroid (blocks are convex).
            if dot(n, sub(fc, c)) < 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            if dot(n, view.to_camera) <= 0.0 {
                continue;
            }
            out.push(ScreenFace {
                pts: f
                    .iter()
                    .map(|p| (dot(*p, view.right), dot(*p, view.up)))
                    .collect(),
                depth: dot(fc, view.to_camera),
                shade: AMBIENT + (1.0 - AMBIENT) * dot(n, view.light).max(0.0),
                block: bi,
            });
        }
    }
    // Far (small depth) first; ties by block then input order keep the output deterministic.
    out.sort_by(|a, b| a.depth.total_cmp(&b.depth).then(a.block.cmp(&b.block)));
    Ok(out)
}

/// Distinct colours for fragments ranked by size: the first from a vivid qualitative set,
/// the rest spaced by the golden angle in hue so that neighbours in rank never look alike.
pub(crate) fn fragment_colour(rank: usize) -> RGBColor {
    const VIVID: [RGBColor; 10] = [
        RGBColor(230, 75, 53),
        RGBColor(77, 187, 213),
        RGBColor(0, 160, 135),
        RGBColor(60, 84, 136),
        RGBColor(243, 155, 127),
        RGBColor(132, 145, 180),
        RGBColor(145, 209, 194),
        RGBColor(220, 0, 0),
        RGBColor(126, 97, 72),
        RGBColor(176, 156, 133),
    ];
    if rank < VIVID.len() {
        return VIVID[rank];
    }
    let h = ((rank - VIVID.len()) as f64 * 137.507_764) % 360.0;
    let c = HSLColor(h / 360.0, 0.6, 0.5).to_backend_color().rgb;
    RGBColor(c.0, c.1, c.2)
}

/// Colour per block after breakage: fragments ranked by block count (largest first, ties by
/// id), so the primary fragments always get the most distinct colours.
pub(crate) fn block_colours(fragment_of_block: &[usize]) -> (Vec<RGBColor>, usize) {
    let mut sizes = std::collections::BTreeMap::<usize, usize>::new();
    for &f in fragment_of_block {
        *sizes.entry(f).or_default() += 1;
    }
    let mut ranked: Vec<(usize, usize)> = sizes.into_iter().collect();
    ranked.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let rank: std::collections::BTreeMap<usize, usize> = ranked
        .iter()
        .enumerate()
        .map(|(r, (f, _))| (*f, r))
        .collect();
    (
        fragment_of_block
            .iter()
            .map(|f| fragment_colour(rank[f]))
            .collect(),
        ranked.len(),
    )
}

/// Sand colour of the intact grain.
const SAND: RGBColor = RGBColor(214, 188, 138);

fn shaded(c: RGBColor, s: f64) -> RGBColor {
    let f = |v: u8| ((v as f64) * s).round().clamp(0.0, 255.0) as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

pub struct RenderPlot {
    pub(crate) before: Vec<ScreenFace>,
    pub(crate) after: Vec<ScreenFace>,
    pub(crate) colours_after: Vec<RGBColor>,
    pub(crate) titles: [String; 2],
    /// Screen-plane box framed in each panel (x0, y0, x1, y1), m.
    pub(crate) frames: [[f64; 4]; 2],
    /// Blocks (after breakage) left out because they lie beyond the frame.
    pub(crate) hidden_after: std::collections::BTreeSet<usize>,
    /// Per block: its fragment and the mean of its face vertices before and after, m.
    pub(crate) blocks: Vec<(usize, V3, V3)>,
}

/// Mean of a block's face vertices (the point its faces are culled against in `project`).
fn vertex_mean(block: &[Vec<V3>]) -> V3 {
    let (mut c, mut k) = ([0.0; 3], 0usize);
    for p in block.iter().flatten() {
        c = [c[0] + p[0], c[1] + p[1], c[2] + p[2]];
        k += 1;
    }
    let k = k.max(1) as f64;
    [c[0] / k, c[1] / k, c[2] / k]
}

const RW: u32 = 900;
const RH: u32 = 900;

fn bbox<'a>(faces: impl IntoIterator<Item = &'a ScreenFace>) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for f in faces {
        for p in &f.pts {
            b[0] = b[0].min(p.0);
            b[1] = b[1].min(p.1);
            b[2] = b[2].max(p.0);
            b[3] = b[3].max(p.1);
        }
    }
    b
}

/// Scale-bar length: 1, 2 or 5 x 10^k mm, about a quarter of `width_mm`.
pub(crate) fn scale_bar_mm(width_mm: f64) -> f64 {
    let raw = (width_mm / 4.0).max(1e-9);
    let p = 10f64.powf(raw.log10().floor());
    [5.0, 2.0, 1.0]
        .iter()
        .map(|m| m * p)
        .find(|v| *v <= raw)
        .unwrap_or(p)
}

impl Plot for RenderPlot {
    fn size(&self) -> (u32, u32) {
        (2 * RW, RH)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let (top, bottom, margin) = (80.0, 120.0, 50.0);
        let bb = self.frames;
        let span = |b: [f64; 4]| ((b[2] - b[0]).max(1e-12), (b[3] - b[1]).max(1e-12));
        let (wa, ha) = span(bb[0]);
        let (wb, hb) = span(bb[1]);
        // One scale for both panels, so sizes compare directly.
        let s =
            ((RW as f64 - 2.0 * margin) / wa.max(wb)).min((RH as f64 - top - bottom) / ha.max(hb));
        let panels = root.split_evenly((1, 2));
        for (k, area) in panels.iter().enumerate() {
            let faces = if k == 0 { &self.before } else { &self.after };
            let b = bb[k];
            let (cx, cy) = (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]));
            let ox = RW as f64 / 2.0;
            let oy = top + (RH as f64 - top - bottom) / 2.0;
            let px = |p: &(f64, f64)| {
                (
                    (ox + (p.0 - cx) * s).round() as i32,
                    (oy - (p.1 - cy) * s).round() as i32,
                )
            };
            for f in faces.iter() {
                if k == 1 && self.hidden_after.contains(&f.block) {
                    continue;
                }
                let base = if k == 0 {
                    SAND
                } else {
                    self.colours_after[f.block]
                };
                let pts: Vec<(i32, i32)> = f.pts.iter().map(px).collect();
                area.draw(&Polygon::new(pts.clone(), shaded(base, f.shade).filled()))
                    .map_err(pe)?;
                let mut ring = pts;
                ring.push(ring[0]);
                area.draw(&PathElement::new(
                    ring,
                    shaded(base, 0.45 * f.shade).stroke_width(1),
                ))
                .map_err(pe)?;
            }
            area.draw(&Text::new(
                self.titles[k].clone(),
                (24, 20),
                font(canvas::PANEL_TITLE_PX),
            ))
            .map_err(pe)?;
            // Scale bar, bottom left, in mm.
            let width_mm = (wa.max(wb)) * 1e3;
            let bar_mm = scale_bar_mm(width_mm);
            let bar_px = (bar_mm * 1e-3 * s).round() as i32;
            let y0 = RH as i32 - 60;
            area.draw(&Rectangle::new(
                [(40, y0), (40 + bar_px, y0 + 10)],
                BLACK.filled(),
            ))
            .map_err(pe)?;
            area.draw(&Text::new(
                format!("{} mm", text::short(bar_mm, 2)),
                (40, y0 - 40),
                font(canvas::TICK_PX),
            ))
            .map_err(pe)?;
            // Loading axis.
            let ax = RW as i32 - 70;
            area.draw(&PathElement::new(
                vec![(ax, y0 + 10), (ax, y0 - 60)],
                BLACK.stroke_width(3),
            ))
            .map_err(pe)?;
            area.draw(&Polygon::new(
                vec![(ax - 10, y0 - 55), (ax + 10, y0 - 55), (ax, y0 - 75)],
                BLACK.filled(),
            ))
            .map_err(pe)?;
            area.draw(&Text::new(
                "z (load)",
                (ax - 110, y0 - 40),
                font(canvas::TICK_PX),
            ))
            .map_err(pe)?;
        }
        Ok(())
    }

    /// One row per block: its fragment, its position (mean of its face vertices, mm, grain
    /// frame, z the loading axis) before and after, and whether panel (b) shows it.
    fn table(&self) -> Table {
        let mut t = Table::new(&[
            "block",
            "fragment",
            "x_before_mm",
            "y_before_mm",
            "z_before_mm",
            "x_after_mm",
            "y_after_mm",
            "z_after_mm",
            "shown_after",
        ]);
        for (i, (f, b, a)) in self.blocks.iter().enumerate() {
            let mut row = vec![i.to_string(), f.to_string()];
            row.extend(b.iter().chain(a).map(|v| cell(v * 1e3)));
            row.push((!self.hidden_after.contains(&i)).to_string());
            t.rows.push(row);
        }
        t
    }
}

fn check(r: &BreakageRendering) -> Result<(), String> {
    let (nb, na, nf) = (
        r.blocks_before.len(),
        r.blocks_after.len(),
        r.fragment_of_block.len(),
    );
    if nb == 0 {
        return Err("the rendering has no blocks".into());
    }
    if na != nb || nf != nb {
        return Err(format!(
            "the rendering has {nb} blocks before, {na} after and {nf} fragment ids: they must match"
        ));
    }
    Ok(())
}

/// Fig. 10: the rendered grain before (sand colour) and after breakage (one colour per
/// fragment, largest fragments in the most distinct colours), side by side at the same scale.
/// Skipped when the results hold no rendering; inconsistent rendering data are an error.
pub fn breakage_figure(r: &StudyResults) -> Result<Option<Planned<RenderPlot>>, StudyFigureError> {
    const ID: &str = "fig10_breakage_rendering";
    let Some(rd) = &r.rendering else {
        return Ok(None);
    };
    let err = |reason: String| StudyFigureError::Data {
        figure: ID.into(),
        reason,
    };
    check(rd).map_err(err)?;
    let view = View::oblique();
    let before = project(&rd.blocks_before, view).map_err(|e| err(format!("before: {e}")))?;
    let after = project(&rd.blocks_after, view).map_err(|e| err(format!("after: {e}")))?;
    if before.is_empty() || after.is_empty() {
        return Err(err("no visible face: every face is degenerate".into()));
    }
    let (colours_after, n_frag) = block_colours(&rd.fragment_of_block);
    // Frame the after panel on the fragments of at least MIN_FRAGMENT_BLOCKS blocks: a single
    // block thrown far from the platens would otherwise shrink the grain to a dot. Fines
    // beyond that frame (plus a margin) are left out, and the caption says how many.
    let mut frag_size = std::collections::BTreeMap::<usize, usize>::new();
    for &f in &rd.fragment_of_block {
        *frag_size.entry(f).or_default() += 1;
    }
    let big = |b: usize| frag_size[&rd.fragment_of_block[b]] >= super::MIN_FRAGMENT_BLOCKS;
    let frame_after = if after.iter().any(|f| big(f.block)) {
        let b = bbox(after.iter().filter(|f| big(f.block)));
        // Keep a margin of 10 % so fines just beside the fragments stay in view.
        let (mx, my) = (0.1 * (b[2] - b[0]), 0.1 * (b[3] - b[1]));
        [b[0] - mx, b[1] - my, b[2] + mx, b[3] + my]
    } else {
        bbox(&after)
    };
    let full = bbox(&after);
    let clipped: std::collections::BTreeSet<usize> = after
        .iter()
        .filter(|f| {
            f.pts.iter().any(|p| {
                p.0 < frame_after[0]
                    || p.0 > frame_after[2]
                    || p.1 < frame_after[1]
                    || p.1 > frame_after[3]
            })
        })
        .filter(|f| !big(f.block))
        .map(|f| f.block)
        .collect();
    let frame_before = bbox(&before);
    let frame_after = if clipped.is_empty() {
        full
    } else {
        frame_after
    };
    let clip_note = if clipped.is_empty() {
        String::new()
    } else {
        format!(
            " {} block(s) of small fragments thrown beyond the frame are not shown.",
            clipped.len()
        )
    };
    let primary = r
        .grains
        .iter()
        .find(|g| g.label == rd.label)
        .and_then(|g| g.crush.as_ref())
        .map(|c| c.n_primary_fragments);
    let primary_text = primary
        .map(|p| format!(", {p} primary"))
        .unwrap_or_default();
    let nb = rd.blocks_before.len();
    Ok(Some(Planned {
        id: ID,
        title: format!("Grain {} before and after breakage", rd.label),
        caption: format!(
            "Grain {} as {nb} bonded blocks before loading (left) and at the end of the crushing test \
             (right), where each colour is one fragment ({n_frag} fragments{primary_text}; the largest \
             fragments have the most distinct colours). Orthographic view from azimuth −35°, elevation \
             20°, loading axis z vertical; both sides at the same scale (paper Fig. 10).{clip_note}",
            rd.label
        ),
        plot: RenderPlot {
            before,
            after,
            colours_after,
            frames: [frame_before, frame_after],
            hidden_after: clipped,
            blocks: rd
                .fragment_of_block
                .iter()
                .zip(rd.blocks_before.iter().zip(&rd.blocks_after))
                .map(|(f, (b, a))| (*f, vertex_mean(b), vertex_mean(a)))
                .collect(),
            titles: [
                format!("(a) before breakage: {nb} blocks"),
                format!("(b) after breakage: {n_frag} fragments"),
            ],
        },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(o: V3, s: f64) -> Vec<Vec<V3>> {
        let p = |i: usize| {
            [
                o[0] + s * (i & 1) as f64,
                o[1] + s * ((i >> 1) & 1) as f64,
                o[2] + s * ((i >> 2) & 1) as f64,
            ]
        };
        [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ]
        .iter()
        .map(|f| f.iter().map(|&i| p(i)).collect())
        .collect()
    }

    #[test]
    fn a_cube_shows_three_faces() {
        // From an oblique view above, exactly three faces of a cube are visible, and the top
        // face is among them.
        let faces = project(&[cube([0.0; 3], 1.0)], View::oblique()).unwrap();
        assert_eq!(faces.len(), 3);
        // The projected areas of the visible faces of a unit cube sum to |c_x|+|c_y|+|c_z|.
        let area = |p: &[(f64, f64)]| {
            let mut a = 0.0;
            for i in 0..p.len() {
                let (x0, y0) = p[i];
                let (x1, y1) = p[(i + 1) % p.len()];
                a += x0 * y1 - x1 * y0;
            }
            0.5 * a.abs()
        };
        let v = View::oblique();
        let expect = v.to_camera.iter().map(|c| c.abs()).sum::<f64>();
        let got: f64 = faces.iter().map(|f| area(&f.pts)).sum();
        assert!((got - expect).abs() < 1e-12, "{got} vs {expect}");
    }

    #[test]
    fn painter_order_far_to_near() {
        let v = View::oblique();
        let near = cube(
            [
                v.to_camera[0] * 5.0,
                v.to_camera[1] * 5.0,
                v.to_camera[2] * 5.0,
            ],
            1.0,
        );
        let far = cube([0.0; 3], 1.0);
        let faces = project(&[near, far], v).unwrap();
        // All faces of the far cube (block 1) come before those of the near one.
        let first_near = faces.iter().position(|f| f.block == 0).unwrap();
        assert!(faces[..first_near].iter().all(|f| f.block == 1));
        assert!(faces[first_near..].iter().all(|f| f.block == 0));
    }

    #[test]
    fn colours_rank_by_size_and_differ() {
        let (c, n) = block_colours(&[7, 3, 3, 3, 7, 9]);
        assert_eq!(n, 3);
        assert_eq!(c[1], fragment_colour(0)); // fragment 3 is the largest
        assert_eq!(c[0], fragment_colour(1));
        assert_eq!(c[5], fragment_colour(2));
        let cols: Vec<RGBColor> = (0..40).map(fragment_colour).collect();
        for i in 0..cols.len() {
            for j in 0..i {
                assert_ne!(cols[i], cols[j], "{i} {j}");
            }
        }
    }

    #[test]
    fn a_block_thrown_far_does_not_shrink_the_grain() {
        let mut before = Vec::new();
        let mut after = Vec::new();
        let mut frag = Vec::new();
        for i in 0..4 {
            let o = [i as f64 * 1e-4, 0.0, 0.0];
            before.push(cube(o, 1e-4));
            let o2 = if i == 3 { [0.1, 0.0, 0.0] } else { o };
            after.push(cube(o2, 1e-4));
            frag.push(if i == 3 { 9 } else { 0 });
        }
        let r = StudyResults {
            rendering: Some(BreakageRendering {
                label: 1,
                blocks_before: before,
                blocks_after: after,
                fragment_of_block: frag,
            }),
            ..Default::default()
        };
        let p = breakage_figure(&r).unwrap().unwrap();
        let w = |b: [f64; 4]| b[2] - b[0];
        assert!(
            w(p.plot.frames[1]) < 2.0 * w(p.plot.frames[0]),
            "{:?}",
            p.plot.frames
        );
        assert_eq!(
            p.plot.hidden_after.iter().copied().collect::<Vec<_>>(),
            vec![3]
        );
        assert!(
            p.caption.contains("1 block(s) of small fragments"),
            "{}",
            p.caption
        );
    }

    #[test]
    fn bad_rendering_data() {
        let mut r = BreakageRendering {
            label: 1,
            blocks_before: vec![cube([0.0; 3], 1.0)],
            blocks_after: vec![],
            fragment_of_block: vec![0],
        };
        assert!(check(&r).is_err());
        r.blocks_after = vec![cube([0.0; 3], 1.0)];
        assert!(check(&r).is_ok());
        r.blocks_after[0][0][0][1] = f64::NAN;
        assert!(project(&r.blocks_after, View::oblique()).is_err());
    }
}
