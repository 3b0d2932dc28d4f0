//! Seed-prompt mode (issue 4, item 4): prompts placed from the classical pipeline's grains
//! instead of the n x n grid.
//!
//! The grid spends most of its 1024 prompts on pore space and on sections that other prompts
//! already hit (box NMS then throws the duplicates away). The classical pipeline
//! (`grainbreak_segment::segment`: threshold, distance map, markers, watershed) already says
//! where grain sections are, so a few prompts per section suffice: per z-slice, every 2D
//! connected piece of a classical grain's section gets 1 to `per_section` points at the maxima
//! of its own distance map (the most interior pixels, where SAM's answer is least ambiguous).
//! Extra points go to further maxima at least one inradius away from the chosen ones, so that
//! a section the classical pipeline merged from two grains (two distance maxima) still gets a
//! prompt in each. SAM then draws the boundaries itself; the classical result only places the
//! prompts.

use crate::error::{Result, SamError};
use grainbreak_segment::edt::distance_transform_edt;
use std::collections::BTreeMap;

/// Prompts (x, y) in image pixel coordinates (pixel centres) for one slice of labels
/// (`h` x `w`, row-major, 0 = background; each non-zero value one section). Points are
/// returned in increasing label order, most interior first; at most `per_section` per label.
///
/// Interior means: distance to the nearest pixel outside the section (another label or
/// background, 4-neighbourhood boundary), so touching sections are told apart.
pub fn seed_points(
    labels: &[u32],
    h: usize,
    w: usize,
    per_section: usize,
) -> Result<Vec<[f64; 2]>> {
    if labels.len() != h * w || h == 0 || w == 0 {
        return Err(SamError::InvalidParameter {
            name: "seed labels",
            reason: format!("{} labels for a {h} x {w} slice", labels.len()),
        });
    }
    if per_section == 0 {
        return Err(SamError::InvalidParameter {
            name: "seed_points_per_section",
            reason: "must be >= 1".into(),
        });
    }
    // Interior: same label as every in-image 4-neighbour.
    let inner: Vec<bool> = (0..h * w)
        .map(|i| {
            let l = labels[i];
            let (y, x) = (i / w, i % w);
            l != 0
                && (y == 0 || labels[i - w] == l)
                && (y + 1 == h || labels[i + w] == l)
                && (x == 0 || labels[i - 1] == l)
                && (x + 1 == w || labels[i + 1] == l)
        })
        .collect();
    let d = distance_transform_edt(&inner, [1, h, w], [1.0, 1.0, 1.0]).map_err(|e| {
        SamError::InvalidParameter {
            name: "seed labels",
            reason: e.to_string(),
        }
    })?;
    let mut by_label: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, &l) in labels.iter().enumerate() {
        if l != 0 {
            by_label.entry(l).or_default().push(i);
        }
    }
    let mut out = Vec::new();
    for pix in by_label.values() {
        // Most interior pixel (the first in raster order on ties); boundary-only sections
        // (d = 0 everywhere) still get their first pixel.
        let best = |ok: &dyn Fn(usize) -> bool| -> Option<usize> {
            let mut b: Option<usize> = None;
            for &i in pix.iter().filter(|&&i| ok(i)) {
                if b.is_none_or(|j| d[i] > d[j]) {
                    b = Some(i);
                }
            }
            b
        };
        let first = best(&|_| true).expect("a label has at least one pixel");
        let dmax = d[first] as f64;
        let mut chosen = vec![first];
        while chosen.len() < per_section && dmax >= 1.0 {
            let far = |i: usize| {
                (d[i] as f64) >= 0.5 * dmax
                    && chosen.iter().all(|&j| {
                        let (dy, dx) = (
                            (i / w) as f64 - (j / w) as f64,
                            (i % w) as f64 - (j % w) as f64,
                        );
                        dy * dy + dx * dx > dmax * dmax
                    })
            };
            match best(&far) {
                Some(i) => chosen.push(i),
                None => break,
            }
        }
        out.extend(
            chosen
                .iter()
                .map(|&i| [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5]),
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::seed_points;

    #[test]
    fn one_point_at_the_centre_of_a_square_and_two_in_a_dumbbell() {
        // 9 x 9 square of label 3 inside a 15 x 15 slice: centre pixel (7, 7).
        let (h, w) = (15, 15);
        let mut l = vec![0u32; h * w];
        for y in 3..12 {
            for x in 3..12 {
                l[y * w + x] = 3;
            }
        }
        assert_eq!(seed_points(&l, h, w, 3).unwrap(), vec![[7.5, 7.5]]);
        // Two 7 x 7 squares joined by a 1-pixel bridge, one label: two maxima, one per lobe.
        let (h, w) = (9, 20);
        let mut l = vec![0u32; h * w];
        for y in 1..8 {
            for x in (1..8).chain(11..18) {
                l[y * w + x] = 1;
            }
        }
        for x in 8..11 {
            l[4 * w + x] = 1;
        }
        let p = seed_points(&l, h, w, 3).unwrap();
        // The lobe centres (d = 3; pixels nearer the bridge see the bridge's corners).
        assert_eq!(p, vec![[4.5, 4.5], [14.5, 4.5]]);
        assert_eq!(seed_points(&l, h, w, 1).unwrap(), vec![[4.5, 4.5]]);
        assert!(seed_points(&l, h, w, 0).is_err());
        assert!(seed_points(&l[1..], h, w, 1).is_err());
    }
}
