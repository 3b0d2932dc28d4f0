//! Seed-prompt mode against the full grid with the ideal-SAM stand-in (`OracleModel`),
//! through the real AMG, label policy and stitching, on a phantom whose classical
//! segmentation places the seeds: every grain the grid recovers, the seeds recover too, with
//! a fraction of the prompts. (Prompt coverage only: the oracle answers the true section.)

use grainbreak_sam::oracle::recovered_grains;
use grainbreak_sam::{segment_volume, OracleModel, PromptMode, SamVolumeOptions};
use grainbreak_segment::pipeline::{segment, SegmentParams};
use grainbreak_volume::phantom::{generate, PhantomParams};

#[test]
fn seed_prompts_recover_every_grain_the_grid_recovers() {
    let shape = [16, 80, 80];
    let ph = generate(&PhantomParams {
        shape,
        n_grains: 15,
        seed: 3,
        ..PhantomParams::default()
    })
    .unwrap();
    let gt = ph.labels.data().to_vec();
    let grey = ph.grey.data();
    let sp = ph.labels.spacing_m();
    let (classical, _) = segment(grey, shape, sp, &SegmentParams::default(), &|_| {}).unwrap();
    let oracle = OracleModel { truth: &gt, shape };
    let mut og = SamVolumeOptions::default();
    og.amg.points_per_side = 16;
    let mut os = og.clone();
    os.prompts = PromptMode::Seeds { per_section: 3 };
    let (lg, sg) = segment_volume(grey, shape, sp, &oracle, &og, None, &|_, _| {}).unwrap();
    let (ls, ss) =
        segment_volume(grey, shape, sp, &oracle, &os, Some(&classical), &|_, _| {}).unwrap();
    let rg = recovered_grains(&lg, &gt).unwrap();
    let rs = recovered_grains(&ls, &gt).unwrap();
    let n_gt = {
        let mut v: Vec<u32> = gt.iter().cloned().filter(|&l| l != 0).collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    // The oracle answers exact sections, so the grid finds (nearly) every grain...
    assert!(
        rg.len() * 10 >= n_gt * 9,
        "grid recovered {} of {n_gt}",
        rg.len()
    );
    // ...and the seeds find every one of those.
    let missed: Vec<_> = rg.difference(&rs).collect();
    assert!(missed.is_empty(), "grains the seeds miss: {missed:?}");
    let pg: usize = sg.slices.iter().map(|s| s.prompts).sum();
    let ps: usize = ss.slices.iter().map(|s| s.prompts).sum();
    assert_eq!(pg, 256 * shape[0]);
    assert!(
        ps > 0 && ps * 4 < pg,
        "{ps} seed prompts vs {pg} grid prompts"
    );
    // Seed mode without seed labels is an error, not a panic.
    assert!(segment_volume(grey, shape, sp, &oracle, &os, None, &|_, _| {}).is_err());
    assert!(segment_volume(grey, shape, sp, &oracle, &os, Some(&gt[1..]), &|_, _| {}).is_err());
}
