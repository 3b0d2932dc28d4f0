//! `grainbreak segment --method sam`: the paper's reconstruction (SAM on every z-slice, 2D
//! masks stitched into 3D grains). The options are always accepted, so that a build without
//! the model says how to get it instead of rejecting the flags; the model itself is behind the
//! `sam` cargo feature (candle is a long build).

use super::Args;
use anyhow::Result;
use std::path::PathBuf;

/// `--prompts`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prompts {
    Grid,
    Seeds,
}

/// Options of `--method sam` (ignored by the other methods).
#[derive(clap::Args, Clone, Debug)]
pub struct SamArgs {
    /// SAM checkpoint: the official sam_vit_{b,l,h}_*.pth, mobile_sam.pt, or a .safetensors
    /// conversion; the variant is read from the tensors.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Point grid per side (the paper: 32, i.e. 1024 prompts per slice).
    #[arg(long, default_value_t = 32)]
    pub points_per_side: usize,
    /// Prompt placement: `grid` (the paper's n x n points) or `seeds` (1 to
    /// --seed-points-per-section points per 2D section of a classical segmentation, at its
    /// distance-map maxima: a few dozen prompts per slice instead of 1024).
    #[arg(long, value_enum, default_value_t = Prompts::Grid)]
    pub prompts: Prompts,
    /// Seed mode: at most this many prompts per grain section.
    #[arg(long, default_value_t = 3)]
    pub seed_points_per_section: usize,
    /// Seed mode: label volume whose sections receive the prompts (e.g. the output of
    /// `grainbreak segment` with the default method); without it the classical pipeline runs
    /// first with its default parameters.
    #[arg(long, value_name = "LABELS")]
    pub seed_labels: Option<PathBuf>,
    /// Prompts per generator batch (the reference: 64).
    #[arg(long, default_value_t = 64)]
    pub points_per_batch: usize,
    /// Keep masks with predicted IoU above this (0 disables).
    #[arg(long, default_value_t = 0.88)]
    pub pred_iou_thresh: f64,
    /// Keep masks with stability score at least this (0 disables).
    #[arg(long, default_value_t = 0.95)]
    pub stability_thresh: f64,
    /// Logit offset of the stability score.
    #[arg(long, default_value_t = 1.0)]
    pub stability_offset: f32,
    /// Box NMS IoU threshold.
    #[arg(long, default_value_t = 0.7)]
    pub box_nms: f64,
    /// Remove holes and islands smaller than this many pixels from each mask (0 = off).
    #[arg(long, default_value_t = 0)]
    pub min_mask_region_area: u64,
    /// Percentiles LOW:HIGH of the whole volume mapped to grey 0..255 for SAM.
    #[arg(long, default_value = "0.5:99.5", value_name = "LOW:HIGH")]
    pub sam_window: String,
    /// Drop masks whose mean grey value (input units) is below this (pore masks).
    #[arg(long)]
    pub pore_grey: Option<f32>,
    /// Drop masks covering more than this fraction of the slice (background masks).
    #[arg(long, default_value_t = 0.5)]
    pub max_mask_fraction: f64,
    /// Minimum pixels of a grain section in a slice.
    #[arg(long, default_value_t = 10)]
    pub min_section_area: u64,
    /// Stitching: minimum link weight between sections of neighbouring slices.
    #[arg(long, default_value_t = 0.5)]
    pub min_overlap: f64,
    /// Stitching: link weight `overlap` (shared / smaller section) or `iou`.
    #[arg(long, value_enum, default_value_t = grainbreak_segment::stitch::LinkWeight::OverlapFraction)]
    pub link_weight: grainbreak_segment::stitch::LinkWeight,
    /// Stitching: missing slices bridged by gap closing.
    #[arg(long, default_value_t = 2)]
    pub max_gap: usize,
    /// Stitching: minimum z-extent of a grain, in slices.
    #[arg(long, default_value_t = 2)]
    pub min_z: usize,
    /// Stitching: do not attach track pieces to a neighbouring grain.
    #[arg(long)]
    pub no_attach: bool,
    /// Refine the stitched grains with a 3D seeded watershed of the solid's distance map.
    #[arg(long)]
    pub refine: bool,
    /// Prompts decoded together (about 40 MB of memory each).
    #[arg(long, default_value_t = 16)]
    pub decode_batch: usize,
    /// Slices processed at the same time (each needs its own ~1-4 GB).
    #[arg(long, default_value_t = 1)]
    pub slice_workers: usize,
    /// Device: cpu, cuda or cuda:N (cuda needs a build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Engine check: candle-transformers' image encoder instead of grainbreak's CPU
    /// encoder (same network; for A/B timing).
    #[arg(long)]
    pub sam_candle_encoder: bool,
    /// Engine check: the decoder's portable loops instead of its AVX2 + FMA intrinsics.
    #[arg(long)]
    pub sam_portable_kernels: bool,
    /// Print the decoder's stage times per batch to stderr.
    #[arg(long)]
    pub sam_profile: bool,
}

#[cfg(not(feature = "sam"))]
pub fn run(_a: &Args) -> Result<()> {
    anyhow::bail!(
        "--method sam needs the Segment Anything model, which this build of grainbreak leaves \
         out: rebuild with `cargo build --release -p grainbreak --features sam` (add `cuda` for \
         GPUs); see crates/sam/README.md for the checkpoints"
    )
}

#[cfg(feature = "sam")]
pub fn run(a: &Args) -> Result<()> {
    use super::super::common::{self, ValueName};
    use anyhow::{bail, Context};
    use grainbreak_sam::{segment_volume, DeviceChoice, PromptMode, SamModel, SamVolumeOptions};
    use grainbreak_segment::stitch::RefineOptions;
    use grainbreak_volume::{AnyVolume, Volume};
    use std::time::Instant;

    let s = &a.sam;
    let Some(ck) = &s.checkpoint else {
        bail!("--method sam needs --checkpoint FILE (e.g. sam_vit_h_4b8939.pth or mobile_sam.pt)")
    };
    let (lo, hi) = s.sam_window.split_once(':').with_context(|| {
        format!(
            "--sam-window `{}`: give LOW:HIGH percentiles, e.g. 0.5:99.5",
            s.sam_window
        )
    })?;
    let mut o = SamVolumeOptions {
        window_percentiles: (
            lo.trim().parse().context("--sam-window low")?,
            hi.trim().parse().context("--sam-window high")?,
        ),
        decode_batch: s.decode_batch,
        slice_workers: s.slice_workers,
        refine: s.refine.then(RefineOptions::default),
        ..Default::default()
    };
    o.amg.points_per_side = s.points_per_side;
    if s.prompts == Prompts::Seeds {
        if s.seed_points_per_section == 0 {
            bail!("--seed-points-per-section must be >= 1");
        }
        o.prompts = PromptMode::Seeds {
            per_section: s.seed_points_per_section,
        };
    } else if s.seed_labels.is_some() {
        bail!("--seed-labels needs --prompts seeds");
    }
    o.amg.points_per_batch = s.points_per_batch;
    o.amg.pred_iou_thresh = s.pred_iou_thresh;
    o.amg.stability_score_thresh = s.stability_thresh;
    o.amg.stability_score_offset = s.stability_offset;
    o.amg.box_nms_thresh = s.box_nms;
    o.amg.min_mask_region_area = s.min_mask_region_area;
    o.policy.pore_grey = s.pore_grey;
    o.policy.max_area_fraction = s.max_mask_fraction;
    o.policy.min_area = s.min_section_area;
    o.stitch.min_overlap = s.min_overlap;
    o.stitch.weight = s.link_weight;
    o.stitch.max_gap = s.max_gap;
    o.stitch.min_z = s.min_z;
    if s.no_attach {
        o.stitch.attach_fraction = None;
    }

    let t0 = Instant::now();
    let device = DeviceChoice::parse(&s.device)?;
    let mut model = SamModel::load(ck, device)?;
    model.set_options(grainbreak_sam::SamOptions {
        candle_encoder: s.sam_candle_encoder,
        portable_kernels: s.sam_portable_kernels,
        profile: s.sam_profile,
    });
    let t_model = t0.elapsed().as_secs_f64();
    let (vol, _) = common::load(&a.volume, &a.input)?;
    let (shape, spacing, origin) = (vol.shape(), vol.spacing_m(), vol.origin_m());
    // Seed mode: the classical labels whose sections receive the prompts.
    let t_seeds = Instant::now();
    let seeds: Option<Vec<u32>> = if s.prompts != Prompts::Seeds {
        None
    } else if let Some(path) = &s.seed_labels {
        let (sv, _) = common::load(path, &a.input)?;
        if sv.shape() != shape {
            bail!(
                "--seed-labels {}: shape {:?}, the volume is {:?}",
                path.display(),
                sv.shape(),
                shape
            );
        }
        Some(match sv {
            AnyVolume::U8(v) => v.data().iter().map(|&l| l as u32).collect(),
            AnyVolume::U16(v) => v.data().iter().map(|&l| l as u32).collect(),
            AnyVolume::U32(v) => v.data().to_vec(),
            AnyVolume::F32(_) => bail!(
                "--seed-labels {}: float volume; give integer labels",
                path.display()
            ),
        })
    } else {
        use grainbreak_segment::pipeline::{segment, SegmentParams};
        let p = SegmentParams::default();
        let none = |_: &str| {};
        let (l, _) = match &vol {
            AnyVolume::U8(v) => segment(v.data(), shape, spacing, &p, &none)?,
            AnyVolume::U16(v) => segment(v.data(), shape, spacing, &p, &none)?,
            AnyVolume::U32(v) => segment(v.data(), shape, spacing, &p, &none)?,
            AnyVolume::F32(v) => segment(v.data(), shape, spacing, &p, &none)?,
        };
        Some(l)
    };
    let t_seeds = t_seeds.elapsed().as_secs_f64();
    let sd = seeds.as_deref();
    let pb = common::progress(shape[0] as u64, "sam slices", a.json);
    let cb = |done: usize, _total: usize| pb.set_position(done as u64);
    let (labels, summary) = match &vol {
        AnyVolume::U8(v) => segment_volume(v.data(), shape, spacing, &model, &o, sd, &cb)?,
        AnyVolume::U16(v) => segment_volume(v.data(), shape, spacing, &model, &o, sd, &cb)?,
        AnyVolume::U32(v) => segment_volume(v.data(), shape, spacing, &model, &o, sd, &cb)?,
        AnyVolume::F32(v) => segment_volume(v.data(), shape, spacing, &model, &o, sd, &cb)?,
    };
    pb.finish_and_clear();
    drop(vol);
    let out = Volume::new(shape, spacing, labels)?.with_origin(origin);
    grainbreak_volume::write_labels(&a.out, &out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    let total = t0.elapsed().as_secs_f64();
    let json = serde_json::json!({
        "input": a.volume.display().to_string(),
        "output": a.out.display().to_string(),
        "method": "sam",
        "checkpoint": ck.display().to_string(),
        "shape": shape,
        "voxel_size_um": spacing.map(|s| s * 1e6),
        "n_grains": summary.n_grains,
        "model_load_s": t_model,
        "prompts": s.prompts,
        "engine": model.options(),
        "seed_labels_s": t_seeds,
        "total_s": total,
        "threads": rayon::current_num_threads(),
        "sam": serde_json::to_value(&summary)?,
    });
    if let Some(path) = &a.summary {
        let text = serde_json::to_string_pretty(&json)?;
        grainbreak_volume::atomic::write_atomic_bytes(path, text.as_bytes())?;
    }
    if a.json {
        println!("{json}");
        return Ok(());
    }
    let t = &summary.amg_total;
    let p = &summary.policy_total;
    let st = &summary.stitch;
    println!(
        "{} grains in {} ({}x{}x{} voxels, {}), {}",
        summary.n_grains,
        a.out.display(),
        shape[0],
        shape[1],
        shape[2],
        common::spacing_um(spacing),
        summary.model
    );
    let n_prompts: usize = summary.slices.iter().map(|sl| sl.prompts).sum();
    println!(
        "  window {:.4}..{:.4} (input grey units) | {} prompts, {:.1} prompts/slice",
        summary.window[0],
        summary.window[1],
        s.prompts.name(),
        n_prompts as f64 / shape[0].max(1) as f64
    );
    println!(
        "  masks: {} candidates, dropped pred-IoU {} / stability {} / NMS {} / small-region NMS {}, kept {}",
        t.candidates, t.dropped_pred_iou, t.dropped_stability, t.dropped_nms, t.dropped_small_region_nms, t.kept
    );
    println!(
        "  label policy: dropped pore {} / too large {}, hidden {}, small pieces {}, sections {}",
        p.dropped_pore, p.dropped_too_large, p.hidden, p.pieces_too_small, p.labels_out
    );
    println!(
        "  stitching: {} links, {} bridge cuts, {} gaps closed, {} pieces attached, {} short objects dropped{}",
        st.links,
        st.bridge_cuts,
        st.gaps_closed,
        st.pieces_attached,
        st.objects_dropped,
        if summary.refined { ", refined in 3D" } else { "" }
    );
    for sl in &summary.slices {
        println!(
            "  slice {:>4}: {:>5} prompts, {:>5} kept -> {:>4} sections  (encode {:.2} s, AMG {:.2} s)",
            sl.z, sl.prompts, sl.amg.kept, sl.policy.labels_out, sl.encode_s, sl.decode_s
        );
    }
    for (step, sec) in &summary.timings {
        println!("  {:<26} {:>8.3} s", step, sec);
    }
    println!("  {:<26} {:>8.3} s", "total", total);
    Ok(())
}
