//! `grainbreak stitch`: stitch a stack of independently labelled z-slices (for example SAM's
//! per-slice mask maps) into 3D grains.

use super::common::{self, InputArgs};
use anyhow::{bail, Context, Result};
use grainbreak_segment::stitch::{
    label_slice_components, refine_watershed, stitch, LinkWeight, RefineOptions, StitchOptions,
};
use grainbreak_volume::Volume;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Slice labels: a u8/u16/u32 volume whose z-slices were labelled independently (0 = pore).
    pub slice_labels: PathBuf,
    /// Output 3D labels (u32, grains 1..n; .tif, .nrrd or .raw), written with the input's voxel size.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub input: InputArgs,
    /// Minimum link weight between sections of neighbouring slices, in (0, 1].
    #[arg(long, default_value_t = 0.5)]
    pub min_overlap: f64,
    /// Link weight: `overlap` (shared / smaller section; links a grain's small polar sections)
    /// or `iou` (shared / union, Cellpose's stitch3D rule; leaves caps apart).
    #[arg(long, value_enum, default_value_t = LinkWeight::OverlapFraction)]
    pub weight: LinkWeight,
    /// Missing slices bridged by gap closing (0 = none, at most 8).
    #[arg(long, default_value_t = 2)]
    pub max_gap: usize,
    /// Do not draw the sections of closed gaps.
    #[arg(long)]
    pub no_fill_gaps: bool,
    /// Attach a track piece lying at least this fraction inside a section of the neighbouring
    /// slice to that grain (branches of non-convex grains).
    #[arg(long, default_value_t = 0.7)]
    pub attach_fraction: f64,
    /// Attach a piece only if its volume is at most this fraction of the grain it joins (a
    /// lobe of a non-convex grain is small; a grain under another's overhang is not).
    #[arg(long, default_value_t = 0.1)]
    pub attach_max_volume_ratio: f64,
    /// Attach a piece only if its section at the junction is at least this fraction of its
    /// own largest section (a lobe meets its grain at full width; a separate grain under an
    /// overhang meets it with its narrowing cap), in (0, 1].
    #[arg(long, default_value_t = 0.5)]
    pub attach_cap_ratio: f64,
    /// Disable the junction-width test of piece attachment.
    #[arg(long)]
    pub no_attach_cap: bool,
    /// Disable piece attachment.
    #[arg(long)]
    pub no_attach: bool,
    /// Cut a track where its section area falls below this fraction of the largest area on
    /// both sides (two grains stacked in z, linked cap to cap), in (0, 1).
    #[arg(long, default_value_t = 0.5)]
    pub valley_ratio: f64,
    /// Disable the valley cut.
    #[arg(long)]
    pub no_valley: bool,
    /// Minimum z-extent of a kept grain, in slices.
    #[arg(long, default_value_t = 2)]
    pub min_z: usize,
    /// Minimum z-extent of a grain reaching the first or last slice (the scan's ends cut grains
    /// to any thickness).
    #[arg(long, default_value_t = 1)]
    pub min_z_ends: usize,
    /// Split every in-slice label into its 8-connected pieces before stitching.
    #[arg(long)]
    pub split_pieces: bool,
    /// Refine in 3D: seeded watershed of the distance map of the solid (non-zero input) with
    /// the cores of the stitched grains as markers.
    #[arg(long)]
    pub refine: bool,
    /// Core of a grain used as its marker in --refine: distance >= this fraction of its maximum.
    #[arg(long, default_value_t = 0.5)]
    pub core_fraction: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let t0 = Instant::now();
    common::refuse_overwrite(&[&a.slice_labels], &[&a.out])?;
    let (v, _) = common::load(&a.slice_labels, &a.input)?;
    let v = v
        .into_labels()
        .with_context(|| format!("{}: not an integer label volume", a.slice_labels.display()))?;
    let (shape, spacing, origin) = (v.shape(), v.spacing_m(), v.origin_m());
    if shape[0] < 2 {
        bail!(
            "{}: {} z-slice(s); stitching needs at least 2",
            a.slice_labels.display(),
            shape[0]
        );
    }
    let o = StitchOptions {
        weight: a.weight,
        min_overlap: a.min_overlap,
        max_gap: a.max_gap,
        fill_gaps: !a.no_fill_gaps,
        attach_fraction: if a.no_attach {
            None
        } else {
            Some(a.attach_fraction)
        },
        attach_max_volume_ratio: a.attach_max_volume_ratio,
        attach_cap_ratio: (!a.no_attach_cap).then_some(a.attach_cap_ratio),
        min_z: a.min_z,
        min_z_ends: a.min_z_ends,
        valley_ratio: (!a.no_valley).then_some(a.valley_ratio),
    };
    let pb = common::progress(3, "stitch", a.json);
    let input = if a.split_pieces {
        label_slice_components(v.data(), shape, true)?
    } else {
        v.data().to_vec()
    };
    drop(v);
    let (mut labels, rep) = stitch(&input, shape, &o)?;
    pb.inc(1);
    let mut n_after_refine = None;
    if a.refine {
        pb.set_message("refine");
        let solid: Vec<bool> = input.iter().map(|&l| l != 0).collect();
        labels = refine_watershed(
            &labels,
            &solid,
            shape,
            spacing,
            &RefineOptions {
                core_fraction: a.core_fraction,
            },
        )?;
        let mut u: Vec<u32> = labels.iter().cloned().filter(|&l| l != 0).collect();
        u.sort_unstable();
        u.dedup();
        n_after_refine = Some(u.len() as u64);
    }
    pb.inc(1);
    pb.set_message("write");
    let out = Volume::new(shape, spacing, labels)?.with_origin(origin);
    grainbreak_volume::write_labels(&a.out, &out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    pb.finish_and_clear();
    let n_grains = n_after_refine.unwrap_or(rep.n_grains);
    if a.json {
        let mut j = serde_json::to_value(&rep)?;
        j["n_grains"] = n_grains.into();
        j["refined"] = a.refine.into();
        j["options"] = serde_json::to_value(o)?;
        j["shape_zyx"] = serde_json::to_value(shape)?;
        j["out"] = a.out.display().to_string().into();
        j["seconds"] = t0.elapsed().as_secs_f64().into();
        println!("{j}");
    } else {
        println!(
            "{} grains from {} sections in {} slices{} -> {}",
            n_grains,
            rep.n_sections,
            shape[0],
            if a.refine { " (refined in 3D)" } else { "" },
            a.out.display()
        );
        println!(
            "  links {} | bridge sections cut {} | gaps closed {} ({} px filled)",
            rep.links, rep.bridge_cuts, rep.gaps_closed, rep.gap_pixels_filled
        );
        println!(
            "  pieces attached {} | dropped (< {} slices, < {} at the ends) {} objects, {} voxels",
            rep.pieces_attached, o.min_z, o.min_z_ends, rep.objects_dropped, rep.voxels_dropped
        );
        println!("  voxel size {}", common::spacing_um(spacing));
        println!("  {:.2} s", t0.elapsed().as_secs_f64());
    }
    Ok(())
}
