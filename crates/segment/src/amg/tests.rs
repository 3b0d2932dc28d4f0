//! AMG post-processing against hand-computed values of the reference formulas, and the whole
//! generation loop with a deterministic stand-in predictor.

use super::generator::{generate_masks, AmgOptions, MaskPredictor, Prediction};
use super::geometry::*;
use super::masks::*;
use super::policy::{masks_to_labels, LabelPolicy};
use crate::error::Result;

#[test]
fn point_grid_matches_build_point_grid() {
    assert_eq!(
        point_grid(2).unwrap(),
        vec![[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]]
    );
    let g = point_grid(32).unwrap();
    assert_eq!(g.len(), 1024);
    assert_eq!(g[0], [1.0 / 64.0, 1.0 / 64.0]);
    assert!((g[1][0] - 3.0 / 64.0).abs() < 1e-15 && g[1][1] == 1.0 / 64.0);
    assert!((g[1023][0] - 63.0 / 64.0).abs() < 1e-15 && (g[1023][1] - 63.0 / 64.0).abs() < 1e-15);
    assert_eq!(point_grid(1).unwrap(), vec![[0.5, 0.5]]);
    assert!(point_grid(0).is_err());
    let s = scaled_grid(2, 100, 200).unwrap();
    assert_eq!(s[1], [150.0, 25.0]);
}

#[test]
fn resize_longest_side_geometry() {
    assert_eq!(preprocess_shape(1400, 1400, 1024).unwrap(), (1024, 1024));
    assert_eq!(preprocess_shape(700, 1400, 1024).unwrap(), (512, 1024));
    assert_eq!(preprocess_shape(1400, 1000, 1024).unwrap(), (1024, 731)); // 731.43
    assert_eq!(preprocess_shape(3, 5, 1024).unwrap(), (614, 1024)); // 614.4
    assert!(preprocess_shape(0, 5, 1024).is_err());
    let c = apply_coords(&[[5.0, 3.0], [2.5, 1.5]], 3, 5).unwrap();
    assert_eq!(c[0][0], 1024.0);
    assert!((c[0][1] - 614.0).abs() < 1e-12);
    assert!((c[1][1] - 307.0).abs() < 1e-12);
}

#[test]
fn bilinear_matches_torch_interpolate_align_corners_false() {
    // F.interpolate(tensor([[0., 1.], [2., 3.]])[None, None], (4, 4), mode="bilinear").
    let up = resize_bilinear(&[0.0, 1.0, 2.0, 3.0], 2, 2, 4, 4).unwrap();
    let want = [
        0.0, 0.25, 0.75, 1.0, 0.5, 0.75, 1.25, 1.5, 1.5, 1.75, 2.25, 2.5, 2.0, 2.25, 2.75, 3.0,
    ];
    for (a, b) in up.iter().zip(want) {
        assert!((a - b).abs() < 1e-6, "{up:?}");
    }
    // 4 -> 2 without antialiasing averages the two middle neighbours of each output.
    let src: Vec<f32> = (0..4).map(|v| v as f32).collect();
    assert_eq!(resize_bilinear(&src, 1, 4, 1, 2).unwrap(), vec![0.5, 2.5]);
    assert!(resize_bilinear(&src, 2, 4, 1, 2).is_err());
    // Full post-processing: a constant map stays constant; a step stays where it was.
    let lr = vec![3.0f32; LOW_RES * LOW_RES];
    let full = postprocess_logits(&lr, 512, 1024, 700, 1400).unwrap();
    assert_eq!(full.len(), 700 * 1400);
    assert!(full.iter().all(|&v| (v - 3.0).abs() < 1e-6));
}

/// The sparse post-processing (first resize evaluated only where the second reads) against
/// the literal two resizes of the reference: bit-identical, for slices smaller and larger
/// than the encoder input and non-square ones.
#[test]
fn postprocess_equals_the_two_full_resizes() {
    let mut x = 12345u64;
    let lr: Vec<f32> = (0..LOW_RES * LOW_RES)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 40.0
        })
        .collect();
    for (h, w) in [(96, 96), (700, 1400), (1400, 1400), (1024, 1024), (37, 80)] {
        let (ih, iw) = preprocess_shape(h, w, IMG_SIZE).unwrap();
        let up = resize_bilinear(&lr, LOW_RES, LOW_RES, IMG_SIZE, IMG_SIZE).unwrap();
        let mut crop = Vec::new();
        for y in 0..ih {
            crop.extend_from_slice(&up[y * IMG_SIZE..y * IMG_SIZE + iw]);
        }
        let want = resize_bilinear(&crop, ih, iw, h, w).unwrap();
        let got = postprocess_logits(&lr, ih, iw, h, w).unwrap();
        assert!(want == got, "{h} x {w}");
    }
    assert!(postprocess_logits(&lr[1..], 1024, 1024, 8, 8).is_err());
}

#[test]
fn normalisation_padding_and_window() {
    let rgb = [124u8, 116, 104, 0, 0, 0];
    let t = normalize_and_pad(&rgb, 1, 2).unwrap();
    assert!((t[0] - (124.0 - 123.675) / 58.395).abs() < 1e-6);
    assert!((t[IMG_SIZE * IMG_SIZE] - (116.0 - 116.28) / 57.12).abs() < 1e-6);
    assert!((t[1] - (-123.675 / 58.395)).abs() < 1e-6);
    assert_eq!(t[2], 0.0, "padding is zero after normalisation");
    assert_eq!(
        window_to_u8(&[0.0, 5.0, 10.0, 20.0, -1.0], 0.0, 10.0).unwrap(),
        vec![0, 128, 255, 255, 0]
    );
    assert!(window_to_u8(&[f32::NAN], 0.0, 1.0).is_err());
    assert!(window_to_u8(&[1.0], 1.0, 1.0).is_err());
}

#[test]
fn stability_score_values() {
    // > +1: {1.5, 2.5}; > -1: {-0.5, 0.5, 1.5, 2.5} -> 2 / 4.
    assert_eq!(stability_score(&[-2.0, -0.5, 0.5, 1.5, 2.5], 0.0, 1.0), 0.5);
    // Strict comparisons: 1.0 is not > 1, -1.0 is not > -1.
    assert_eq!(stability_score(&[1.0, -1.0], 0.0, 1.0), 0.0);
    assert_eq!(stability_score(&[1.0, 1.01], 0.0, 1.0), 0.5);
    assert_eq!(
        stability_score(&[-5.0; 4], 0.0, 1.0),
        0.0,
        "0/0 fails the filter"
    );
    assert_eq!(stability_score(&[4.0, 4.0, 0.5], 2.0, 1.0), 1.0);
}

#[test]
fn boxes_and_nms_order() {
    let mut m = vec![false; 5 * 6];
    m[6 + 2] = true;
    m[3 * 6 + 4] = true;
    assert_eq!(mask_to_box(&m, 5, 6), [2.0, 1.0, 4.0, 3.0]);
    assert_eq!(mask_to_box(&[false; 4], 2, 2), [0.0; 4]);
    let b = [
        [0.0, 0.0, 10.0, 10.0],
        [0.0, 0.0, 10.0, 10.0],
        [1.0, 1.0, 11.0, 11.0],
        [20.0, 20.0, 30.0, 30.0],
    ];
    assert!((box_iou(&b[0], &b[2]) - 81.0 / 119.0).abs() < 1e-12);
    let s = [0.9, 0.99, 0.95, 0.5];
    assert_eq!(nms(&b, &s, 0.7).unwrap(), vec![1, 2, 3]);
    assert_eq!(nms(&b, &s, 0.6).unwrap(), vec![1, 3]);
    // IoU exactly at the threshold is kept (strict >).
    assert_eq!(
        nms(
            &[[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 10.0, 7.0]],
            &[1.0, 0.5],
            0.7
        )
        .unwrap(),
        vec![0, 1]
    );
    // Ties keep input order.
    assert_eq!(
        nms(
            &[[0.0, 0.0, 1.0, 1.0], [5.0, 5.0, 6.0, 6.0]],
            &[1.0, 1.0],
            0.7
        )
        .unwrap(),
        vec![0, 1]
    );
    assert!(nms(&b, &s[..2], 0.7).is_err());
    assert!(nms(&b[..1], &[f64::NAN], 0.7).is_err());
}

#[test]
fn crop_edge_filter() {
    let full = [0.0, 0.0, 100.0, 80.0];
    assert!(
        !is_box_near_crop_edge(&[0.0, 0.0, 10.0, 10.0], full, full, 20.0),
        "image edges never count"
    );
    let crop = [50.0, 0.0, 100.0, 80.0];
    assert!(
        is_box_near_crop_edge(&[5.0, 30.0, 20.0, 40.0], crop, full, 20.0),
        "near the inner crop edge x = 50"
    );
    assert!(!is_box_near_crop_edge(
        &[25.0, 30.0, 30.0, 40.0],
        crop,
        full,
        20.0
    ));
}

#[test]
fn hole_and_island_removal() {
    let (h, w) = (9, 9);
    let mut m = vec![false; h * w];
    for y in 1..=5 {
        for x in 1..=5 {
            m[y * w + x] = true;
        }
    }
    m[3 * w + 3] = false; // 1-pixel hole
    m[7 * w + 7] = true; // 2-pixel island
    m[7 * w + 8] = true;
    let (f, ch) = remove_small_regions(&m, h, w, 3, RegionMode::Holes);
    assert!(ch && f[3 * w + 3]);
    assert_eq!(f.iter().filter(|&&v| v).count(), 27);
    let (g, ch) = remove_small_regions(&f, h, w, 3, RegionMode::Islands);
    assert!(ch && !g[7 * w + 7] && g[3 * w + 3]);
    assert_eq!(g.iter().filter(|&&v| v).count(), 25);
    // Every island small: the largest is kept.
    let (k, ch) = remove_small_regions(&m, h, w, 30, RegionMode::Islands);
    assert!(ch);
    assert_eq!(k.iter().filter(|&&v| v).count(), 24);
    // Nothing below the threshold: unchanged.
    let (u, ch) = remove_small_regions(&m, h, w, 1, RegionMode::Holes);
    assert!(!ch && u == m);
    // 8-connectivity: a diagonal neighbour is the same island.
    let mut d = vec![false; 16];
    d[0] = true;
    d[5] = true;
    let (dd, ch) = remove_small_regions(&d, 4, 4, 2, RegionMode::Islands);
    assert!(!ch && dd == d);
}

/// Stand-in model: for a point, mask 0 is the region of the known label image containing the
/// point (logit +8 inside, -8 outside) with predicted IoU 0.95, plus a 4 x 4 px speck of +8
/// in the top-left corner for points in region 1; mask 1 the same with IoU 0.5 (fails the IoU
/// filter); mask 2 an unstable map of 0.5 everywhere (stability 0).
struct StandIn {
    lab: Vec<u32>,
    h: usize,
    w: usize,
    calls: usize,
}

impl MaskPredictor for StandIn {
    fn predict(&mut self, points: &[[f64; 2]]) -> Result<Vec<Prediction>> {
        self.calls += 1;
        let (ih, iw) = preprocess_shape(self.h, self.w, IMG_SIZE)?;
        let at = |x: f64, y: f64| -> Option<u32> {
            let (ox, oy) = (x * self.w as f64 / iw as f64, y * self.h as f64 / ih as f64);
            if ox < 0.0 || oy < 0.0 || ox >= self.w as f64 || oy >= self.h as f64 {
                None
            } else {
                Some(self.lab[oy as usize * self.w + ox as usize])
            }
        };
        Ok(points
            .iter()
            .map(|p| {
                let l = at(p[0], p[1]).unwrap();
                let mut m0 = vec![-8f32; LOW_RES * LOW_RES];
                for i in 0..LOW_RES {
                    for j in 0..LOW_RES {
                        let (cx, cy) = (4.0 * j as f64 + 2.0, 4.0 * i as f64 + 2.0);
                        let ox = cx * self.w as f64 / iw as f64;
                        let oy = cy * self.h as f64 / ih as f64;
                        if at(cx, cy) == Some(l) || (l == 1 && ox < 4.0 && oy < 4.0) {
                            m0[i * LOW_RES + j] = 8.0;
                        }
                    }
                }
                Prediction {
                    low_res_logits: [m0.clone(), m0, vec![0.5; LOW_RES * LOW_RES]],
                    iou: [0.95, 0.5, 0.99],
                }
            })
            .collect())
    }
}

fn rect_image() -> (Vec<u32>, usize, usize) {
    let (h, w) = (48, 64);
    let mut lab = vec![0u32; h * w];
    for y in 8..24 {
        for x in 10..30 {
            lab[y * w + x] = 1;
        }
    }
    for y in 26..44 {
        for x in 36..60 {
            lab[y * w + x] = 2;
        }
    }
    (lab, h, w)
}

fn iou_with(mask: &[bool], lab: &[u32], l: u32) -> f64 {
    let i = mask.iter().zip(lab).filter(|(&m, &g)| m && g == l).count() as f64;
    let u = mask.iter().zip(lab).filter(|(&m, &g)| m || g == l).count() as f64;
    i / u
}

#[test]
fn generation_loop_with_stand_in_predictor() {
    let (lab, h, w) = rect_image();
    let mut p = StandIn {
        lab: lab.clone(),
        h,
        w,
        calls: 0,
    };
    let o = AmgOptions {
        points_per_side: 16,
        ..AmgOptions::default()
    };
    let (masks, st) = generate_masks(&mut p, h, w, &o).unwrap();
    assert_eq!(p.calls, 4, "256 points in batches of 64");
    assert_eq!(st.candidates, 768);
    assert_eq!(st.dropped_pred_iou, 256);
    assert_eq!(st.dropped_stability, 256);
    // Duplicates of the three regions (rect 1 + speck, rect 2, background) collapse in NMS.
    assert_eq!(masks.len(), 3, "{st:?}");
    assert_eq!(st.kept, 3);
    let best = |l: u32| {
        masks
            .iter()
            .map(|m| iou_with(&m.mask, &lab, l))
            .fold(0.0, f64::max)
    };
    assert!(best(2) > 0.97, "{}", best(2));
    assert!(best(1) > 0.9, "{}", best(1));
    // With small-region removal the speck (16 px) goes away and rectangle 1 is exact-ish.
    let o2 = AmgOptions {
        min_mask_region_area: 25,
        ..o
    };
    let (masks2, st2) = generate_masks(&mut p, h, w, &o2).unwrap();
    assert_eq!(masks2.len(), 3, "{st2:?}");
    let m1 = masks2
        .iter()
        .find(|m| iou_with(&m.mask, &lab, 1) > 0.5)
        .unwrap();
    assert!(!m1.mask[w + 1], "speck removed");
    assert!(iou_with(&m1.mask, &lab, 1) > 0.97);
    assert_eq!(m1.bbox[0], 10.0);

    // Label policy: the background mask is too large; rect 2 is dark (pore) when grey is given.
    let (l, ps) = masks_to_labels(&masks2, h, w, None, &LabelPolicy::default()).unwrap();
    assert_eq!((ps.dropped_too_large, ps.labels_out), (1, 2));
    assert_eq!(l[16 * w + 20], 1);
    assert_eq!(l[30 * w + 40], 2);
    let grey: Vec<f32> = lab
        .iter()
        .map(|&g| if g == 1 { 200.0 } else { 20.0 })
        .collect();
    let (l, ps) = masks_to_labels(
        &masks2,
        h,
        w,
        Some(&grey),
        &LabelPolicy {
            pore_grey: Some(100.0),
            ..LabelPolicy::default()
        },
    )
    .unwrap();
    assert_eq!((ps.dropped_pore, ps.labels_out), (1, 1));
    assert_eq!(l[30 * w + 40], 0);
    assert!(generate_masks(
        &mut p,
        h,
        w,
        &AmgOptions {
            pred_iou_thresh: 2.0,
            ..o
        }
    )
    .is_err());
}

#[test]
fn policy_paints_small_masks_over_large_and_splits_pieces() {
    use super::generator::MaskRecord;
    let (h, w) = (10, 10);
    let rec = |f: &dyn Fn(usize, usize) -> bool| {
        let mask: Vec<bool> = (0..h * w).map(|i| f(i / w, i % w)).collect();
        MaskRecord {
            area: mask.iter().filter(|&&v| v).count() as u64,
            bbox: mask_to_box(&mask, h, w),
            mask,
            predicted_iou: 0.9,
            stability_score: 1.0,
            point: [0.0; 2],
        }
    };
    // A large mask (rows 0..5) and a small one nested in its middle columns: the small wins,
    // and the large is left as two pieces, left and right. A 3-pixel speck is dropped.
    let big = rec(&|y, _| y < 5);
    let small = rec(&|y, x| y < 5 && (4..6).contains(&x));
    let speck = rec(&|y, x| y == 8 && x < 3);
    let (l, st) = masks_to_labels(
        &[big, small, speck],
        h,
        w,
        None,
        &LabelPolicy {
            min_area: 5,
            ..LabelPolicy::default()
        },
    )
    .unwrap();
    assert_eq!(st.labels_out, 3);
    assert_eq!(st.pieces_too_small, 1);
    let (a, b, c) = (l[0], l[4], l[9]);
    assert!(a != b && b != c && a != c && a != 0);
    assert_eq!(l[8 * w], 0);
}
