//! The stitcher on a phantom's truth relabelled slice by slice (issue 20's test): each grain's
//! section split into its 2D connected pieces, ids shuffled per slice, 2 % of the sections
//! dropped. A stitcher that keeps grains apart and bridges the gaps gets the grains back.

use grainbreak_segment::score::{score, ScoreOptions};
use grainbreak_segment::stitch::{label_slice_components, stitch, StitchOptions};
use grainbreak_volume::phantom::{generate, Packing, PhantomParams};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

fn relabelled(truth: &[u32], shape: [usize; 3], seed: u64) -> Vec<u32> {
    let pieces = label_slice_components(truth, shape, true).unwrap();
    let plane = shape[1] * shape[2];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![0u32; truth.len()];
    for z in 0..shape[0] {
        let sl = &pieces[z * plane..(z + 1) * plane];
        let n = sl.iter().copied().max().unwrap_or(0) as usize;
        let mut ids: Vec<u32> = (1..=n as u32).collect();
        ids.shuffle(&mut rng);
        let dropped: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < 0.02).collect();
        for (o, &k) in out[z * plane..(z + 1) * plane].iter_mut().zip(sl) {
            if k != 0 && !dropped[k as usize - 1] {
                *o = ids[k as usize - 1];
            }
        }
    }
    out
}

#[test]
fn relabelled_slices_of_a_dense_phantom_give_the_grains_back() {
    let p = PhantomParams {
        shape: [64, 192, 192],
        n_grains: 80,
        packing: Packing::Dense,
        seed: 7,
        ..PhantomParams::default()
    };
    let ph = generate(&p).unwrap();
    let (truth, shape) = (ph.labels.data(), ph.labels.shape());
    let n_truth = ph.grains.len() as f64;
    let input = relabelled(truth, shape, 1);
    let run = |o: &StitchOptions| {
        let (out, _) = stitch(&input, shape, o).unwrap();
        score(&out, truth, shape, ScoreOptions::default()).unwrap()
    };
    let s = run(&StitchOptions::default());
    let found = s.frac_iou_gt_05.unwrap();
    let count_err = (s.n_pred as f64 - n_truth) / n_truth;
    assert!(
        found >= 0.98,
        "{:.1} % of the grains found: {s:?}",
        100.0 * found
    );
    assert!(
        count_err.abs() <= 0.05,
        "count error {:+.1} %: {s:?}",
        100.0 * count_err
    );
    // Without the valley cut and the size limit on attached pieces (the rules before issue
    // 20), grains under another's overhang were merged into it.
    let old = run(&StitchOptions {
        valley_ratio: None,
        attach_max_volume_ratio: 1e9,
        ..StitchOptions::default()
    });
    eprintln!(
        "truth {n_truth}: now {} grains, {:.1} % found, SA50 {:.3}, {} merged; before: {} grains, \
         {:.1} % found, SA50 {:.3}, {} merged",
        s.n_pred,
        100.0 * found,
        s.sa50,
        s.n_merged,
        old.n_pred,
        100.0 * old.frac_iou_gt_05.unwrap(),
        old.sa50,
        old.n_merged
    );
    assert!(
        old.n_merged > s.n_merged && old.sa50 < s.sa50,
        "old {old:?} new {s:?}"
    );
}
