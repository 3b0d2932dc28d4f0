//! The saddle merge's ratio chosen from the data, on the two kinds of packing it tells apart
//! (crates/segment/README.md, "The default markers"): convex cells pressed together along flat
//! facets, and balls meeting at necks. Both start from the exact solid mask, so only the
//! markers and the merge are tested.

use grainbreak_segment::pipeline::{
    segment_mask, Markers, SaddleMerge, SegmentParams, DEFAULT_MERGE_OVER,
};
use grainbreak_segment::saddle::{SADDLE_RATIO_FLUSH, SADDLE_RATIO_NECKED};
use grainbreak_segment::score::{score, ScoreOptions};
use rand::{Rng, SeedableRng};

/// Points on a grid of `counts` cells of edge `pitch` (one at each cell centre), each moved
/// by up to `jitter` voxels along every axis.
fn jittered_grid(seed: u64, counts: [usize; 3], pitch: f64, jitter: f64) -> Vec<[f64; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for gz in 0..counts[0] {
        for gy in 0..counts[1] {
            for gx in 0..counts[2] {
                let mut at =
                    |g: usize| pitch * (g as f64 + 0.5) + rng.random_range(-jitter..jitter);
                out.push([at(gz), at(gy), at(gx)]);
            }
        }
    }
    out
}

/// A 48 x 96 x 96 box of Voronoi cells (seeds on a jittered 12-voxel grid): a voxel belongs to
/// its nearest seed; cells are rounded by a ball of radius 7.5 about their seed, and a pair of
/// neighbours is either a flush contact (probability 0.6: solid up to their shared bisector
/// plane, the gen2 generator's facet contacts) or separated by a two-voxel gap.
fn facet_packing(seed: u64) -> (Vec<bool>, Vec<u32>, [usize; 3]) {
    let shape = [48, 96, 96];
    let seeds = jittered_grid(seed, [4, 8, 8], 12.0, 2.5);
    // Contact or gap per pair, drawn once (the pair's own hash, so the draw is symmetric).
    let contact = |a: usize, b: usize| {
        let (a, b) = (a.min(b) as u64, a.max(b) as u64);
        let mut h = (a * 1_000_003 + b) ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        (h % 1000) < 600
    };
    let [nz, ny, nx] = shape;
    let mut mask = vec![false; nz * ny * nx];
    let mut truth = vec![0u32; nz * ny * nx];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let p = [z as f64, y as f64, x as f64];
                let d2 = |s: &[f64; 3]| (0..3).map(|k| (p[k] - s[k]).powi(2)).sum::<f64>();
                let (mut i, mut j) = (0, 1);
                let (mut di, mut dj) = (f64::MAX, f64::MAX);
                for (k, s) in seeds.iter().enumerate() {
                    let d = d2(s);
                    if d < di {
                        (j, dj) = (i, di);
                        (i, di) = (k, d);
                    } else if d < dj {
                        (j, dj) = (k, d);
                    }
                }
                let sep = (0..3)
                    .map(|k| (seeds[i][k] - seeds[j][k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let to_plane = (dj - di) / (2.0 * sep);
                let solid = di.sqrt() <= 7.5 && (contact(i, j) || to_plane >= 1.0);
                let v = (z * ny + y) * nx + x;
                mask[v] = solid;
                truth[v] = if solid { i as u32 + 1 } else { 0 };
            }
        }
    }
    (mask, truth, shape)
}

/// Balls of radius 8 on a jittered 15-voxel grid (centres 13-17 voxels apart), most overlapping
/// their neighbours a little: contacts are necks.
fn necked_packing(seed: u64) -> (Vec<bool>, Vec<u32>, [usize; 3]) {
    let shape = [46, 92, 92];
    let centres = jittered_grid(seed, [3, 6, 6], 15.0, 1.0);
    let [nz, ny, nx] = shape;
    let mut mask = vec![false; nz * ny * nx];
    let mut truth = vec![0u32; nz * ny * nx];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let p = [z as f64, y as f64, x as f64];
                let (k, d) = centres
                    .iter()
                    .enumerate()
                    .map(|(k, c)| (k, (0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f64>()))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap();
                if d <= 64.0 {
                    let v = (z * ny + y) * nx + x;
                    mask[v] = true;
                    truth[v] = k as u32 + 1;
                }
            }
        }
    }
    (mask, truth, shape)
}

fn spam_chain() -> SegmentParams {
    SegmentParams {
        markers: Markers::HMaxima { h: 1.0 },
        merge_saddle: None,
        merge_over: Some(DEFAULT_MERGE_OVER),
        ..SegmentParams::default()
    }
}

#[test]
fn facet_contacts_get_the_flush_ratio_and_beat_spams_chain() {
    let (mask, truth, shape) = facet_packing(1);
    let (lab, s) = segment_mask(mask.clone(), shape, [1.0; 3], &SegmentParams::default()).unwrap();
    let c = s.saddle.unwrap();
    let q = c.band_density.unwrap();
    let sc = score(&lab, &truth, shape, ScoreOptions::default()).unwrap();
    let (old, _) = segment_mask(mask, shape, [1.0; 3], &spam_chain()).unwrap();
    let so = score(&old, &truth, shape, ScoreOptions::default()).unwrap();
    eprintln!(
        "facets: q {q:.3}, ratio {:.3}, {} grains for {}, SA50 {:.3}, ARI {:.4}; spam's chain {} grains, SA50 {:.3}, ARI {:.4}",
        c.ratio, sc.n_pred, sc.n_gt, sc.sa50, sc.ari, so.n_pred, so.sa50, so.ari
    );
    assert!(q >= 0.8, "band density {q} reads as necked: {c:?}");
    assert_eq!(c.ratio, SADDLE_RATIO_FLUSH);
    assert!(sc.sa50 >= so.sa50 + 0.1, "{} vs {}", sc.sa50, so.sa50);
    assert!(sc.sa50 >= 0.5 && sc.ari >= so.ari, "{sc:?}");
    // The necked ratio here merges facet contacts: the choice is what keeps them apart.
    let necked = SegmentParams {
        merge_saddle: Some(SaddleMerge::Ratio(SADDLE_RATIO_NECKED)),
        ..SegmentParams::default()
    };
    let (mask, _, _) = facet_packing(1);
    let (l75, _) = segment_mask(mask, shape, [1.0; 3], &necked).unwrap();
    let s75 = score(&l75, &truth, shape, ScoreOptions::default()).unwrap();
    eprintln!(
        "facets at {SADDLE_RATIO_NECKED}: {} grains, SA50 {:.3}",
        s75.n_pred, s75.sa50
    );
    assert!(
        s75.n_pred < sc.n_pred && s75.sa50 + 0.1 <= sc.sa50,
        "{s75:?}"
    );
}

#[test]
fn necked_contacts_get_the_necked_ratio() {
    let (mask, truth, shape) = necked_packing(2);
    let (lab, s) = segment_mask(mask, shape, [1.0; 3], &SegmentParams::default()).unwrap();
    let c = s.saddle.unwrap();
    let sc = score(&lab, &truth, shape, ScoreOptions::default()).unwrap();
    eprintln!(
        "necks: q {:?}, ratio {:.3}, {} grains for {}, SA50 {:.3}",
        c.band_density, c.ratio, sc.n_pred, sc.n_gt, sc.sa50
    );
    assert!(c.band_density.unwrap() <= 0.45, "{c:?}");
    assert_eq!(c.ratio, SADDLE_RATIO_NECKED);
    // Every ball found, none split or merged.
    assert_eq!(sc.n_pred, sc.n_gt);
    assert!(sc.sa50 >= 0.99, "{sc:?}");
}

#[test]
fn the_merge_does_not_depend_on_the_thread_count() {
    let (mask, _, shape) = facet_packing(3);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| segment_mask(mask.clone(), shape, [1.0; 3], &SegmentParams::default()))
            .unwrap()
    };
    let (a, sa) = run(1);
    let (b, sb) = run(3);
    assert_eq!(sa.saddle, sb.saddle);
    assert!(sa.saddle.unwrap().merged > 0);
    assert!(a == b, "labels differ between 1 and 3 threads");
}
