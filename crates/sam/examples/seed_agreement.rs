//! Seed prompts vs the full grid (issue 4, item 4) on a phantom, through the real AMG, label
//! policy and z-stitching, with the ideal-SAM stand-in (`OracleModel`: answers the true
//! section under each prompt). Prints prompts per slice, AMG time per slice, and the scores
//! of both modes against the truth and against each other. This measures prompt coverage
//! (does some prompt land in every grain section), not SAM's mask quality.
//!
//! With `--sam-slices K` it also times the random-weight MobileSAM (encoder + decoder +
//! post-processing) on the first K slices in both prompt modes (speed only: random weights
//! give no meaningful masks).
//!
//! Usage: seed_agreement [--shape NZ,NY,NX] [--grains N] [--seed S] [--points-per-side N]
//!                       [--per-section K] [--sam-slices K]

use grainbreak_sam::oracle::recovered_grains;
use grainbreak_sam::random::{random_state_dict, write_safetensors};
use grainbreak_sam::{
    segment_volume, DeviceChoice, ModelSpec, OracleModel, PromptMode, SamModel, SamVolumeOptions,
};
use grainbreak_segment::pipeline::{segment, SegmentParams};
use grainbreak_segment::score::{score, ScoreOptions};
use grainbreak_volume::phantom::{generate, PhantomParams};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| d.to_string())
    };
    let shape: Vec<usize> = get("--shape", "40,160,160")
        .split(',')
        .map(|v| v.parse())
        .collect::<Result<_, _>>()?;
    let shape = [shape[0], shape[1], shape[2]];
    let n_grains: usize = get("--grains", "60").parse()?;
    let seed: u64 = get("--seed", "1").parse()?;
    let n: usize = get("--points-per-side", "32").parse()?;
    let per: usize = get("--per-section", "3").parse()?;
    let sam_slices: usize = get("--sam-slices", "0").parse()?;

    let ph = generate(&PhantomParams {
        shape,
        n_grains,
        seed,
        ..PhantomParams::default()
    })?;
    let gt = ph.labels.data().to_vec();
    let grey = ph.grey.data();
    let spacing = ph.labels.spacing_m();
    let n_gt = {
        let mut v: Vec<u32> = gt.iter().cloned().filter(|&l| l != 0).collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    println!(
        "phantom {shape:?}, {n_gt} grains (seed {seed}), grid {n}x{n}, seeds {per} per section"
    );
    let t = Instant::now();
    let (classical, _) = segment(grey, shape, spacing, &SegmentParams::default(), &|_| {})?;
    println!(
        "classical segmentation (the seeds): {:.2} s",
        t.elapsed().as_secs_f64()
    );

    let oracle = OracleModel { truth: &gt, shape };
    let mut og = SamVolumeOptions::default();
    og.amg.points_per_side = n;
    let mut os = og.clone();
    os.prompts = PromptMode::Seeds { per_section: per };
    let mut runs = Vec::new();
    for (name, o) in [("grid", &og), ("seeds", &os)] {
        let t = Instant::now();
        let (lab, sum) = segment_volume(
            grey,
            shape,
            spacing,
            &oracle,
            o,
            Some(&classical),
            &|_, _| {},
        )?;
        let wall = t.elapsed().as_secs_f64();
        let prompts: usize = sum.slices.iter().map(|s| s.prompts).sum();
        let amg_s: f64 = sum.slices.iter().map(|s| s.decode_s).sum();
        println!(
            "{name:>5}: {:.1} prompts/slice, AMG (oracle + post-processing) {:.3} s/slice, \
             {} grains, {wall:.2} s in all",
            prompts as f64 / shape[0] as f64,
            amg_s / shape[0] as f64,
            sum.n_grains
        );
        runs.push((name, lab));
    }
    let so = ScoreOptions::default();
    let report = |what: &str, a: &[u32], b: &[u32]| -> Result<(), Box<dyn std::error::Error>> {
        let s = score(a, b, shape, so)?;
        println!(
            "{what:<22} ARI {:.4}  mean IoU {}  frac IoU>0.5 {}  grains {} vs {}",
            s.ari,
            s.mean_iou.map_or("-".into(), |v| format!("{v:.4}")),
            s.frac_iou_gt_05.map_or("-".into(), |v| format!("{v:.4}")),
            s.n_pred,
            s.n_gt
        );
        Ok(())
    };
    report("classical vs truth", &classical, &gt)?;
    report("grid vs truth", &runs[0].1, &gt)?;
    report("seeds vs truth", &runs[1].1, &gt)?;
    report("seeds vs grid", &runs[1].1, &runs[0].1)?;
    let rg = recovered_grains(&runs[0].1, &gt)?;
    let rs = recovered_grains(&runs[1].1, &gt)?;
    println!(
        "recovered (IoU > 0.5): grid {}, seeds {}, by the grid only {:?}, by seeds only {:?}",
        rg.len(),
        rs.len(),
        rg.difference(&rs).collect::<Vec<_>>(),
        rs.difference(&rg).collect::<Vec<_>>()
    );

    if sam_slices > 0 {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("random.safetensors");
        write_safetensors(&path, &random_state_dict(&ModelSpec::mobile_sam(), 1)?)?;
        let model = SamModel::load(&path, DeviceChoice::Cpu)?;
        let k = sam_slices.min(shape[0]);
        let plane = shape[1] * shape[2];
        let sub = &grey[..k * plane];
        let seeds = &classical[..k * plane];
        let sub_shape = [k, shape[1], shape[2]];
        // Lowered filters so that the post-processing of every mask is timed too.
        for (name, o) in [("grid", &og), ("seeds", &os)] {
            let t = Instant::now();
            let (_, sum) =
                segment_volume(sub, sub_shape, spacing, &model, o, Some(seeds), &|_, _| {})?;
            let wall = t.elapsed().as_secs_f64();
            let prompts: usize = sum.slices.iter().map(|s| s.prompts).sum();
            let enc: f64 = sum.slices.iter().map(|s| s.encode_s).sum();
            let dec: f64 = sum.slices.iter().map(|s| s.decode_s).sum();
            println!(
                "MobileSAM (random weights) {name:>5}: {:.1} prompts/slice, {:.2} s/slice \
                 (encoder {:.2} s, AMG {:.2} s)",
                prompts as f64 / k as f64,
                wall / k as f64,
                enc / k as f64,
                dec / k as f64
            );
        }
    }
    Ok(())
}
