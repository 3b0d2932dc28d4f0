//! Tests of the stitcher: hand-made stacks with known answers, and per-slice labels drawn from
//! the 3D ground truth of the sand phantom, scored against that truth.

use super::*;
use crate::score::{score, ScoreOptions};

/// Paints a disc of `label` into slice z.
fn disc(v: &mut [u32], shape: [usize; 3], z: usize, cy: f64, cx: f64, r: f64, label: u32) {
    for y in 0..shape[1] {
        for x in 0..shape[2] {
            if (y as f64 - cy).powi(2) + (x as f64 - cx).powi(2) <= r * r {
                v[(z * shape[1] + y) * shape[2] + x] = label;
            }
        }
    }
}

fn distinct(v: &[u32]) -> usize {
    let mut u: Vec<u32> = v.iter().cloned().filter(|&x| x != 0).collect();
    u.sort_unstable();
    u.dedup();
    u.len()
}

fn at(v: &[u32], shape: [usize; 3], z: usize, y: usize, x: usize) -> u32 {
    v[(z * shape[1] + y) * shape[2] + x]
}

fn plain() -> StitchOptions {
    StitchOptions {
        attach_fraction: None,
        min_z: 1,
        ..StitchOptions::default()
    }
}

#[test]
fn two_columns_with_arbitrary_numbering_give_two_grains() {
    let shape = [6, 20, 40];
    let mut v = vec![0u32; 6 * 20 * 40];
    for z in 0..6 {
        // Labels swap and change value from slice to slice: numbering carries no meaning.
        let (a, b) = if z % 2 == 0 {
            (7, 3)
        } else {
            (1000 + z as u32, 2)
        };
        disc(&mut v, shape, z, 10.0, 10.0, 6.0, a);
        disc(&mut v, shape, z, 10.0, 30.0, 6.0, b);
    }
    let (out, rep) = stitch(&v, shape, &plain()).unwrap();
    assert_eq!(rep.n_grains, 2);
    assert_eq!(rep.links, 10);
    // Grain 1 is the first section of slice 0 by input value: the right disc (3 < 7).
    for z in 0..6 {
        assert_eq!(
            (at(&out, shape, z, 10, 10), at(&out, shape, z, 10, 30)),
            (2, 1)
        );
    }
    assert_eq!(rep.grains_per_slice, vec![2; 6]);
}

#[test]
fn grains_touching_across_z_with_offset_do_not_chain() {
    // Grain A in z 0..4, grain B in z 4..8 shifted by 9 px: their touching sections overlap as
    // a lens, 27 % of a disc, below the 0.5 overlap fraction.
    let shape = [8, 20, 40];
    let mut v = vec![0u32; 8 * 20 * 40];
    for z in 0..4 {
        disc(&mut v, shape, z, 10.0, 10.0, 6.0, 1);
    }
    for z in 4..8 {
        disc(&mut v, shape, z, 10.0, 19.0, 6.0, 1);
    }
    let (out, rep) = stitch(&v, shape, &plain()).unwrap();
    assert_eq!(rep.n_grains, 2, "{rep:?}");
    assert_ne!(at(&out, shape, 3, 10, 10), at(&out, shape, 4, 10, 19));
}

#[test]
fn bridge_slice_does_not_chain_two_grains() {
    // Two columns; slice 3 holds one mask covering both (an under-segmented SAM mask).
    let shape = [7, 20, 40];
    let mut v = vec![0u32; 7 * 20 * 40];
    for z in 0..7 {
        if z == 3 {
            disc(&mut v, shape, z, 10.0, 10.0, 6.0, 5);
            disc(&mut v, shape, z, 10.0, 30.0, 6.0, 5);
            for x in 10..30 {
                for y in 8..13 {
                    v[(z * 20 + y) * 40 + x] = 5;
                }
            }
        } else {
            // Above the bridge the left grain narrows, so the bridge's best forward match is
            // the right grain while its best backward match (a tie, broken by index) is the
            // left one: pairwise one-to-one links alone would chain left -> bridge -> right.
            let r = if z > 3 { 4.0 } else { 6.0 };
            disc(&mut v, shape, z, 10.0, 10.0, r, 1);
            disc(&mut v, shape, z, 10.0, 30.0, 6.0, 2);
        }
    }
    for (o, n) in [(plain(), 3), (StitchOptions::default(), 2)] {
        let (out, rep) = stitch(&v, shape, &o).unwrap();
        assert_eq!(rep.n_grains, n, "{rep:?}");
        assert_eq!(rep.bridge_cuts, 1);
        assert_eq!(rep.gaps_closed, 2);
        let (a, b) = (at(&out, shape, 0, 10, 10), at(&out, shape, 0, 10, 30));
        assert_ne!(a, b);
        assert_eq!(at(&out, shape, 6, 10, 10), a);
        assert_eq!(at(&out, shape, 6, 10, 30), b);
        let m = at(&out, shape, 3, 10, 20);
        assert!(m != a && m != b, "bridge kept apart");
        if n == 2 {
            assert_eq!((rep.objects_dropped, m), (1, 0));
            // The 3D refinement hands the bridge's pixels to the grain on either side.
            let solid: Vec<bool> = v.iter().map(|&x| x != 0).collect();
            let r =
                refine_watershed(&out, &solid, shape, [1.0; 3], &RefineOptions::default()).unwrap();
            assert_eq!((at(&r, shape, 3, 10, 10), at(&r, shape, 3, 10, 30)), (a, b));
            assert!(r.iter().zip(&solid).all(|(&l, &s)| (l != 0) == s));
        }
    }
}

#[test]
fn one_and_two_slice_gaps_close_and_are_filled() {
    let shape = [10, 20, 20];
    for gap in [1usize, 2] {
        let mut v = vec![0u32; 10 * 20 * 20];
        for z in 0..10 {
            if !(4..4 + gap).contains(&z) {
                disc(&mut v, shape, z, 10.0, 10.0, 5.0, 9);
            }
        }
        let (out, rep) = stitch(&v, shape, &plain()).unwrap();
        assert_eq!(rep.n_grains, 1, "gap {gap}: {rep:?}");
        assert_eq!(rep.gaps_closed, 1);
        assert_eq!(at(&out, shape, 4, 10, 10), 1, "gap filled");
        let disc_px = v[..400].iter().filter(|&&x| x != 0).count() as u64;
        assert_eq!(rep.gap_pixels_filled, disc_px * gap as u64);
        // max_gap below the gap leaves two grains.
        let (_, rep) = stitch(
            &v,
            shape,
            &StitchOptions {
                max_gap: gap - 1,
                ..plain()
            },
        )
        .unwrap();
        assert_eq!(rep.n_grains, 2);
    }
    // A 3-slice gap is not closed with the default max_gap 2.
    let mut v = vec![0u32; 10 * 20 * 20];
    for z in [0, 1, 2, 6, 7, 8] {
        disc(&mut v, shape, z, 10.0, 10.0, 5.0, 1);
    }
    assert_eq!(stitch(&v, shape, &plain()).unwrap().1.n_grains, 2);
}

#[test]
fn polar_sections_link_by_overlap_fraction_not_by_iou() {
    // A grain whose polar sections (radius 1.5 px, 9 px) are far smaller than the next ones
    // (radius 6, 113 px: IoU 0.08) but lie inside them.
    let shape = [6, 20, 20];
    let mut v = vec![0u32; 6 * 20 * 20];
    for z in 0..6 {
        let r = if z == 0 || z == 5 { 1.5 } else { 6.0 };
        disc(&mut v, shape, z, 10.0, 10.0, r, z as u32 + 1);
    }
    let (_, rep) = stitch(&v, shape, &plain()).unwrap();
    assert_eq!(rep.n_grains, 1);
    let (_, rep) = stitch(
        &v,
        shape,
        &StitchOptions {
            weight: LinkWeight::Iou,
            min_overlap: 0.25,
            ..plain()
        },
    )
    .unwrap();
    assert!(rep.n_grains > 1, "IoU linking leaves caps apart: {rep:?}");
}

#[test]
fn non_convex_piece_attaches_and_min_z_drops_specks() {
    // A U-shaped grain: one section in z 0..3, two separate arms in z 3..6.
    let shape = [6, 20, 40];
    let mut v = vec![0u32; 6 * 20 * 40];
    for z in 0..3 {
        for y in 5..15 {
            for x in 5..35 {
                v[(z * 20 + y) * 40 + x] = 1;
            }
        }
    }
    for z in 3..6 {
        disc(&mut v, shape, z, 10.0, 10.0, 4.0, 1);
        disc(&mut v, shape, z, 10.0, 30.0, 4.0, 2);
    }
    // A one-slice speck elsewhere.
    v[(2 * 20 + 18) * 40 + 38] = 4;
    let (_, rep) = stitch(&v, shape, &plain()).unwrap();
    assert_eq!(rep.n_grains, 3);
    // The second arm is 14 % of the grain's volume: above the default size limit of a piece
    // (0.1, chosen on the independent phantom of bench/segment where larger "pieces" were
    // mostly other grains), so by default it stays a grain of its own ...
    let (_, rep) = stitch(&v, shape, &StitchOptions::default()).unwrap();
    assert_eq!(rep.n_grains, 2, "{rep:?}");
    assert_eq!(rep.pieces_attached, 0);
    // ... and with the limit lifted it joins the U.
    let (out, rep) = stitch(
        &v,
        shape,
        &StitchOptions {
            min_z: 2,
            attach_max_volume_ratio: 0.2,
            ..StitchOptions::default()
        },
    )
    .unwrap();
    assert_eq!(rep.n_grains, 1, "{rep:?}");
    assert_eq!(rep.pieces_attached, 1);
    assert_eq!(rep.objects_dropped, 1);
    assert_eq!(rep.voxels_dropped, 1);
    assert_eq!(at(&out, shape, 2, 18, 38), 0);
}

#[test]
fn a_grain_under_an_overhang_meets_it_with_a_cap_and_stays_apart() {
    // Grain 1: a column in z 0..4 under a slab covering the whole slice in z 4..10 (an
    // overhang). Grain 2: a small ball in z 0..4 under the slab, its top section a narrow cap.
    // The slab's first section links to the column (larger IoU), so the ball's track ends
    // under the slab: the geometry of a lobe joining its grain, except that the ball's
    // junction section is about a third of its largest.
    let shape = [10, 30, 40];
    let mut v = vec![0u32; 10 * 30 * 40];
    for z in 0..10 {
        for y in 0..30 {
            for x in 0..40 {
                let column = z < 4 && (2..10).contains(&y) && (2..10).contains(&x);
                if column || z >= 4 {
                    v[(z * 30 + y) * 40 + x] = 1;
                }
            }
        }
        if z < 4 {
            let dz = z as f64 - 0.5;
            disc(&mut v, shape, z, 20.0, 25.0, (9.0 - dz * dz).sqrt(), 2);
        }
    }
    let (out, rep) = stitch(&v, shape, &StitchOptions::default()).unwrap();
    assert_eq!(rep.n_grains, 2, "{rep:?}");
    assert_eq!(rep.pieces_attached, 0);
    assert_ne!(at(&out, shape, 1, 20, 25), at(&out, shape, 5, 20, 25));
    // Without the junction-width test the ball (about 1 % of the grain's volume) joins it.
    let (_, rep) = stitch(
        &v,
        shape,
        &StitchOptions {
            attach_cap_ratio: None,
            ..StitchOptions::default()
        },
    )
    .unwrap();
    assert_eq!(rep.n_grains, 1, "{rep:?}");
    assert_eq!(rep.pieces_attached, 1);
}

#[test]
fn a_one_slice_piece_joins_one_grain_not_both_of_its_neighbours() {
    // A small column X in z 0..3, a one-pixel section p in slice 3 lying inside X's footprint
    // and inside the large grain Y above (z 4..7). With the IoU weight nothing links p, so it
    // is a piece with a valid junction below (X) and above (Y); joining both would fuse X and
    // Y through one pixel.
    let shape = [7, 20, 40];
    let mut v = vec![0u32; 7 * 20 * 40];
    for z in 0..3 {
        disc(&mut v, shape, z, 10.0, 10.0, 2.0, 1);
    }
    v[(3 * 20 + 10) * 40 + 10] = 2;
    for z in 4..7 {
        for i in 0..20 * 40 {
            v[z * 800 + i] = 3;
        }
    }
    let o = StitchOptions {
        weight: LinkWeight::Iou,
        ..StitchOptions::default()
    };
    let (out, rep) = stitch(&v, shape, &o).unwrap();
    assert_eq!(rep.n_grains, 2, "{rep:?}");
    assert_eq!(rep.pieces_attached, 1);
    // p went to the junction found first at equal shared pixels (below: X).
    assert_eq!(at(&out, shape, 3, 10, 10), at(&out, shape, 1, 10, 10));
    assert_ne!(at(&out, shape, 1, 10, 10), at(&out, shape, 5, 10, 10));
}

#[test]
fn bad_parameters_are_errors() {
    let v = vec![0u32; 8];
    for o in [
        StitchOptions {
            min_overlap: 0.0,
            ..StitchOptions::default()
        },
        StitchOptions {
            min_overlap: f64::NAN,
            ..StitchOptions::default()
        },
        StitchOptions {
            max_gap: 100,
            ..StitchOptions::default()
        },
        StitchOptions {
            min_z: 0,
            ..StitchOptions::default()
        },
        StitchOptions {
            attach_fraction: Some(1.5),
            ..StitchOptions::default()
        },
        StitchOptions {
            min_z_ends: 0,
            ..StitchOptions::default()
        },
        StitchOptions {
            attach_cap_ratio: Some(0.0),
            ..StitchOptions::default()
        },
        StitchOptions {
            attach_cap_ratio: Some(f64::NAN),
            ..StitchOptions::default()
        },
    ] {
        assert!(stitch(&v, [2, 2, 2], &o).is_err());
    }
    assert!(stitch(&v, [2, 2, 3], &StitchOptions::default()).is_err());
    let (out, rep) = stitch(&v, [2, 2, 2], &StitchOptions::default()).unwrap();
    assert_eq!((rep.n_grains, distinct(&out)), (0, 0));
}

/// Per-slice labels drawn from the phantom's 3D truth: 2D connected components of each grain's
/// section, renumbered per slice with a scrambling permutation.
fn phantom_slices(seed: u64) -> (Vec<u32>, Vec<u32>, [usize; 3], [f64; 3]) {
    use grainbreak_volume::phantom::{generate, PhantomParams};
    let ph = generate(&PhantomParams {
        shape: [48, 96, 96],
        n_grains: 30,
        seed,
        ..PhantomParams::default()
    })
    .unwrap();
    let shape = ph.labels.shape();
    let gt = ph.labels.data().to_vec();
    let mut sl = label_slice_components(&gt, shape, false).unwrap();
    for v in sl.iter_mut().filter(|v| **v != 0) {
        *v = v.wrapping_mul(2_654_435_761) | 1;
    }
    (sl, gt, shape, ph.labels.spacing_m())
}

/// Removes the sections listed by (z, in-slice label) and returns how many were removed.
fn damage(sl: &mut [u32], shape: [usize; 3], every: usize) -> usize {
    let plane = shape[1] * shape[2];
    let mut removed = 0;
    for z in 0..shape[0] {
        let p = &mut sl[z * plane..(z + 1) * plane];
        let mut vals: Vec<u32> = p.iter().cloned().filter(|&x| x != 0).collect();
        vals.sort_unstable();
        vals.dedup();
        for (k, &val) in vals.iter().enumerate() {
            if (k + 3 * z) % every == 0 {
                p.iter_mut().filter(|x| **x == val).for_each(|x| *x = 0);
                removed += 1;
            }
        }
    }
    removed
}

#[test]
fn phantom_slices_stitch_back_to_the_truth() {
    let (sl, gt, shape, sp) = phantom_slices(3);
    let so = ScoreOptions {
        gt_is_mask: Some(false),
        ..ScoreOptions::default()
    };
    let (out, rep) = stitch(&sl, shape, &StitchOptions::default()).unwrap();
    let s = score(&out, &gt, shape, so).unwrap();
    eprintln!(
        "phantom perfect slices: {} sections, grains {} vs {} (err {}), ARI {:.4}, SA50 {:.4}, mSA {:.4}, split {} merged {}; {rep:?}",
        rep.n_sections, s.n_pred, s.n_gt, s.count_error, s.ari, s.sa50, s.msa, s.n_split, s.n_merged
    );
    assert!(s.ari > 0.95, "ARI {}", s.ari);
    assert!(s.sa50 > 0.85, "SA50 {}", s.sa50);
    assert!((s.count_error.abs() as f64) <= 0.1 * s.n_gt as f64);
    // IoU-only linking is measurably worse (caps left apart): the options matter.
    let (o2, _) = stitch(
        &sl,
        shape,
        &StitchOptions {
            weight: LinkWeight::Iou,
            min_overlap: 0.25,
            attach_fraction: None,
            min_z: 1,
            ..StitchOptions::default()
        },
    )
    .unwrap();
    let s2 = score(&o2, &gt, shape, so).unwrap();
    eprintln!(
        "IoU-only: grains {} (err {}), ARI {:.4}, SA50 {:.4}",
        s2.n_pred, s2.count_error, s2.ari, s2.sa50
    );
    assert!(s2.count_error > s.count_error);
    let (o3, r3) = stitch(
        &sl,
        shape,
        &StitchOptions {
            attach_fraction: None,
            ..StitchOptions::default()
        },
    )
    .unwrap();
    let s3 = score(&o3, &gt, shape, so).unwrap();
    eprintln!(
        "no piece attachment: grains {} (err {}), ARI {:.4}, SA50 {:.4}, merged {}, dropped {}",
        s3.n_pred, s3.count_error, s3.ari, s3.sa50, s3.n_merged, r3.objects_dropped
    );

    // Missing sections (every 10th) are bridged by gap closing and filled.
    let mut dam = sl.clone();
    let removed = damage(&mut dam, shape, 10);
    let (out, rep) = stitch(&dam, shape, &StitchOptions::default()).unwrap();
    let s3 = score(&out, &gt, shape, so).unwrap();
    eprintln!(
        "10 % sections removed ({removed}): grains {} (err {}), ARI {:.4}, SA50 {:.4}, gaps closed {}",
        s3.n_pred, s3.count_error, s3.ari, s3.sa50, rep.gaps_closed
    );
    assert!(rep.gaps_closed > 0);
    assert!(s3.ari > 0.9 && s3.sa50 > 0.75, "{s3:?}");
    let (nogap, _) = stitch(
        &dam,
        shape,
        &StitchOptions {
            max_gap: 0,
            fill_gaps: false,
            ..StitchOptions::default()
        },
    )
    .unwrap();
    let s4 = score(&nogap, &gt, shape, so).unwrap();
    eprintln!(
        "   without gap closing: grains {} (err {}), ARI {:.4}, SA50 {:.4}",
        s4.n_pred, s4.count_error, s4.ari, s4.sa50
    );
    assert!(s3.sa50 > s4.sa50 && s3.ari > s4.ari);

    // Spurious single-slice masks in the pore (3 x 3 px, every third interior slice) are
    // dropped by the minimum z-extent and do not change the scores.
    let mut spur = dam.clone();
    let mut n_spur = 0;
    for z in (3..shape[0] - 1).step_by(3) {
        let (y0, x0) = ((z * 37) % (shape[1] - 3), (z * 53) % (shape[2] - 3));
        let ok = (0..9).all(|k| gt[(z * shape[1] + y0 + k / 3) * shape[2] + x0 + k % 3] == 0);
        if ok {
            n_spur += 1;
            for k in 0..9 {
                spur[(z * shape[1] + y0 + k / 3) * shape[2] + x0 + k % 3] = 0xFFFF_0000 + z as u32;
            }
        }
    }
    let (o6, r6) = stitch(&spur, shape, &StitchOptions::default()).unwrap();
    let s6 = score(&o6, &gt, shape, so).unwrap();
    eprintln!(
        "   + {n_spur} spurious specks: grains {} (err {}), ARI {:.4}, SA50 {:.4}, dropped {}",
        s6.n_pred, s6.count_error, s6.ari, s6.sa50, r6.objects_dropped
    );
    assert!(n_spur >= 3);
    assert!(r6.objects_dropped >= n_spur as u64);
    assert_eq!(s6.n_pred, s3.n_pred);
    // In an end slice one slice is a grain cut by the scan: kept by default (`min_z_ends` 1),
    // dropped when the ends get the interior's rule.
    let mut end = spur.clone();
    let (y0, x0) = (0..shape[1] - 3)
        .flat_map(|y| (0..shape[2] - 3).map(move |x| (y, x)))
        .find(|&(y, x)| (0..9).all(|k| gt[(y + k / 3) * shape[2] + x + k % 3] == 0))
        .expect("a pore patch in slice 0");
    for k in 0..9 {
        end[(y0 + k / 3) * shape[2] + x0 + k % 3] = 0xFFFF_FFF0;
    }
    let (_, r7) = stitch(&end, shape, &StitchOptions::default()).unwrap();
    assert_eq!(r7.n_grains, r6.n_grains + 1, "{r7:?}");
    let strict = StitchOptions {
        min_z_ends: 2,
        ..StitchOptions::default()
    };
    let (_, r8) = stitch(&end, shape, &strict).unwrap();
    let (_, r9) = stitch(&spur, shape, &strict).unwrap();
    assert_eq!(r8.n_grains, r9.n_grains, "{r8:?}");

    // Refinement with the solid as mask gives back the removed voxels.
    let solid: Vec<bool> = gt.iter().map(|&g| g != 0).collect();
    let r = refine_watershed(&out, &solid, shape, sp, &RefineOptions::default()).unwrap();
    let s5 = score(&r, &gt, shape, so).unwrap();
    eprintln!(
        "   + refine: grains {} (err {}), ARI {:.4}, SA50 {:.4}",
        s5.n_pred, s5.count_error, s5.ari, s5.sa50
    );
    assert!(s5.foreground_accuracy > s3.foreground_accuracy);
}

#[test]
fn deterministic_across_thread_counts() {
    let (sl, _, shape, _) = phantom_slices(5);
    let run = |t| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| stitch(&sl, shape, &StitchOptions::default()).unwrap().0)
    };
    assert_eq!(run(1), run(3));
}

#[test]
fn two_grains_stacked_cap_to_cap_are_cut_at_the_area_valley() {
    // Two balls of radius 6 stacked in z, touching at one point: the overlap rule links the
    // lower ball's last small section to the upper ball's first (one-to-one allows it), so
    // the track's area profile rises, falls to a cap and rises again.
    let shape = [26, 20, 20];
    let mut v = vec![0u32; 26 * 20 * 20];
    for (zc, l) in [(6.5f64, 1u32), (19.0, 1)] {
        for z in 0..26 {
            let dz = z as f64 - zc;
            let r2 = 36.0 - dz * dz;
            if r2 > 0.0 {
                disc(&mut v, shape, z, 10.0, 10.0, r2.sqrt(), l);
            }
        }
    }
    let no_valley = StitchOptions {
        valley_ratio: None,
        ..plain()
    };
    let (_, rep) = stitch(&v, shape, &no_valley).unwrap();
    assert_eq!(
        rep.n_grains, 1,
        "without the cut the stack is one grain: {rep:?}"
    );
    let (out, rep) = stitch(&v, shape, &plain()).unwrap();
    assert_eq!(rep.n_grains, 2, "{rep:?}");
    assert_eq!(rep.valley_cuts, 1);
    // Each ball keeps its own centre slice.
    assert_ne!(at(&out, shape, 6, 10, 10), at(&out, shape, 19, 10, 10));
}
