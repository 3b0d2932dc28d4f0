//! Mask filtering of the reference automatic mask generator
//! (`segment_anything/utils/amg.py`: `calculate_stability_score`, `batched_mask_to_box`,
//! `is_box_near_crop_edge`, `remove_small_regions`, and torchvision's `nms`), as plain
//! functions on row-major `h` x `w` arrays.

use crate::error::{Result, SegmentError};

/// Box `[x0, y0, x1, y1]` in pixels, corners inclusive, as `batched_mask_to_box` returns.
pub type BoxXyxy = [f64; 4];

/// `calculate_stability_score`: #(logits > threshold + offset) / #(logits > threshold -
/// offset), the IoU of the mask thresholded high and low. The reference divides 0 by 0 for a
/// map with no logit above threshold - offset, giving NaN, which fails every `>=` test; this
/// returns 0.0 there, with the same filtering outcome.
pub fn stability_score(logits: &[f32], mask_threshold: f32, offset: f32) -> f64 {
    let (hi, lo) = (mask_threshold + offset, mask_threshold - offset);
    let (mut inter, mut union) = (0u64, 0u64);
    for &v in logits {
        inter += (v > hi) as u64;
        union += (v > lo) as u64;
    }
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// `batched_mask_to_box` for one mask: the tight box of the true pixels, inclusive corners;
/// `[0, 0, 0, 0]` for an empty mask as in the reference.
pub fn mask_to_box(mask: &[bool], h: usize, w: usize) -> BoxXyxy {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for y in 0..h {
        let row = &mask[y * w..(y + 1) * w];
        if let Some(first) = row.iter().position(|&m| m) {
            let last = row.iter().rposition(|&m| m).unwrap();
            x0 = x0.min(first);
            x1 = x1.max(last);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 == usize::MAX {
        [0.0; 4]
    } else {
        [x0 as f64, y0 as f64, x1 as f64, y1 as f64]
    }
}

/// IoU of two boxes as torchvision's `box_iou`: areas are `(x1 - x0) * (y1 - y0)` with no +1,
/// exactly what the reference NMS applies to the inclusive mask boxes.
pub fn box_iou(a: &BoxXyxy, b: &BoxXyxy) -> f64 {
    let area = |r: &BoxXyxy| (r[2] - r[0]) * (r[3] - r[1]);
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let u = area(a) + area(b) - inter;
    if u <= 0.0 {
        0.0
    } else {
        inter / u
    }
}

/// Greedy non-maximum suppression (torchvision `nms`, which `batched_nms` calls with one
/// category): boxes visited by decreasing score, a box is suppressed when its IoU with an
/// already kept box is > `iou_threshold` (strict). Returns kept indices in decreasing score
/// order; equal scores keep their input order (a stable sort, where torch's order is
/// unspecified).
pub fn nms(boxes: &[BoxXyxy], scores: &[f64], iou_threshold: f64) -> Result<Vec<usize>> {
    if boxes.len() != scores.len() {
        return Err(SegmentError::InvalidParameter {
            name: "nms",
            reason: format!("{} boxes but {} scores", boxes.len(), scores.len()),
        });
    }
    if let Some(i) = scores.iter().position(|s| s.is_nan()) {
        return Err(SegmentError::NonFinite {
            index: i,
            value: scores[i],
        });
    }
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let mut keep: Vec<usize> = Vec::new();
    for &i in &order {
        if keep
            .iter()
            .all(|&k| box_iou(&boxes[k], &boxes[i]) <= iou_threshold)
        {
            keep.push(i);
        }
    }
    Ok(keep)
}

/// `is_box_near_crop_edge`: true when the box (in crop coordinates, shifted by the crop's
/// origin) lies within `atol` (20 px in the reference) of an edge of `crop_box` that is not
/// an edge of the original image `orig_box`. With no crops (the paper's setting) it is always
/// false.
pub fn is_box_near_crop_edge(
    b: &BoxXyxy,
    crop_box: [f64; 4],
    orig_box: [f64; 4],
    atol: f64,
) -> bool {
    let u = [
        b[0] + crop_box[0],
        b[1] + crop_box[1],
        b[2] + crop_box[0],
        b[3] + crop_box[1],
    ];
    (0..4).any(|k| (u[k] - crop_box[k]).abs() <= atol && (u[k] - orig_box[k]).abs() > atol)
}

/// 8-connected components of `mask` (h x w); returns (labels 1..=n in raster order of first
/// pixel, 0 = outside, and the pixel count of each label, index 0 unused). cv2's
/// `connectedComponentsWithStats(..., 8)` numbers differently but yields the same regions.
pub fn components8(mask: &[bool], h: usize, w: usize) -> (Vec<u32>, Vec<u64>) {
    let mut lab = vec![0u32; h * w];
    let mut sizes = vec![0u64];
    let mut stack = Vec::new();
    for s in 0..h * w {
        if !mask[s] || lab[s] != 0 {
            continue;
        }
        let id = sizes.len() as u32;
        sizes.push(0);
        lab[s] = id;
        stack.push(s);
        while let Some(i) = stack.pop() {
            sizes[id as usize] += 1;
            let (y, x) = ((i / w) as isize, (i % w) as isize);
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let (yy, xx) = (y + dy, x + dx);
                    if (dy, dx) == (0, 0)
                        || yy < 0
                        || xx < 0
                        || yy >= h as isize
                        || xx >= w as isize
                    {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if mask[j] && lab[j] == 0 {
                        lab[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
    }
    (lab, sizes)
}

/// Which regions [`remove_small_regions`] removes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegionMode {
    /// Fill 8-connected components of the background smaller than the threshold. As in the
    /// reference, the background outside the mask is such a component too: a mask covering
    /// nearly all of a small image gets its outside filled.
    Holes,
    /// Remove 8-connected components of the mask smaller than the threshold; when every one is
    /// small, the largest is kept.
    Islands,
}

/// `remove_small_regions(mask, area_thresh, mode)`: returns the cleaned mask and whether it
/// changed. Regions with area strictly below `area_thresh` count as small.
pub fn remove_small_regions(
    mask: &[bool],
    h: usize,
    w: usize,
    area_thresh: u64,
    mode: RegionMode,
) -> (Vec<bool>, bool) {
    let holes = mode == RegionMode::Holes;
    let working: Vec<bool> = mask.iter().map(|&m| m ^ holes).collect();
    let (lab, sizes) = components8(&working, h, w);
    let small: Vec<bool> = sizes
        .iter()
        .enumerate()
        .map(|(i, &s)| i > 0 && s < area_thresh)
        .collect();
    if !small.iter().any(|&s| s) {
        return (mask.to_vec(), false);
    }
    // fill_labels = [0] + small for holes; the complement (the large islands) for islands.
    let mut fill: Vec<bool> = (0..sizes.len()).map(|i| i == 0 || small[i]).collect();
    if !holes {
        fill.iter_mut().for_each(|f| *f = !*f);
        if !fill.iter().any(|&f| f) {
            // np.argmax over sizes[1:]: the first largest.
            let mut best = 1;
            for i in 2..sizes.len() {
                if sizes[i] > sizes[best] {
                    best = i;
                }
            }
            fill[best] = true;
        }
    }
    (lab.iter().map(|&l| fill[l as usize]).collect(), true)
}
