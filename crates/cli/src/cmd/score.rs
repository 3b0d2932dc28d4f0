//! `grainbreak score`: compare a predicted label volume with a ground truth.

use super::common::{self, InputArgs};
use anyhow::{bail, Context, Result};
use grainbreak_segment::score::{score, slice_z, ScoreOptions};
use grainbreak_segment::Connectivity;
use grainbreak_volume::Volume;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Predicted labels (u8/u16/u32 volume; 0 = pore).
    pub pred: PathBuf,
    /// Ground truth: labels, or a binary mask (one non-zero value; its connected components
    /// become the reference grains). A 2D image is compared with --slice of PRED.
    pub gt: PathBuf,
    /// Compare only plane Z (2D scores). A one-plane ground truth is used as it is.
    #[arg(long, value_name = "Z")]
    pub slice: Option<usize>,
    /// Crop the ground truth to Y0:Y1,X0:X1 (or Z0:Z1,Y0:Y1,X0:X1) before comparing, e.g. to
    /// match a prediction made on a crop of the full scan.
    #[arg(long, value_name = "RANGES")]
    pub gt_crop: Option<String>,
    /// Treat GT as a binary mask (auto-detected when it has one non-zero value).
    #[arg(long, conflicts_with = "gt_labels")]
    pub gt_mask: bool,
    /// Treat GT as labels even if it has one non-zero value.
    #[arg(long)]
    pub gt_labels: bool,
    /// Connectivity for the components of a mask ground truth: 6, 18 or 26.
    #[arg(long, default_value_t = 6)]
    pub mask_connectivity: u32,
    #[command(flatten)]
    pub input: InputArgs,
    /// Two Zarr label volumes compared slab by slab (automatic when they need more than
    /// --memory-limit); --slice, --gt-crop and --gt-mask need the volumes in memory.
    #[arg(long)]
    pub stream: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn load_labels(path: &Path, input: &InputArgs) -> Result<Volume<u32>> {
    let (v, _) = common::load(path, input)?;
    v.into_labels()
        .with_context(|| format!("{}: not an integer label volume", path.display()))
}

fn parse_ranges(s: &str) -> Result<Vec<(usize, usize)>> {
    s.split(',')
        .map(|r| {
            let (a, b) = r
                .split_once(':')
                .with_context(|| format!("--gt-crop range `{r}`: use START:END"))?;
            let (a, b) = (a.trim().parse::<usize>()?, b.trim().parse::<usize>()?);
            if b <= a {
                bail!("--gt-crop range `{r}` is empty");
            }
            Ok((a, b))
        })
        .collect()
}

fn crop(data: &[u32], shape: [usize; 3], r: &[(usize, usize)]) -> Result<(Vec<u32>, [usize; 3])> {
    let r3: [(usize, usize); 3] = match r.len() {
        2 => [(0, shape[0]), r[0], r[1]],
        3 => [r[0], r[1], r[2]],
        _ => bail!("--gt-crop needs 2 (Y,X) or 3 (Z,Y,X) ranges"),
    };
    for (k, &(_, b)) in r3.iter().enumerate() {
        if b > shape[k] {
            bail!(
                "--gt-crop range {:?} exceeds axis {k} of size {}",
                r3[k],
                shape[k]
            );
        }
    }
    let s = [r3[0].1 - r3[0].0, r3[1].1 - r3[1].0, r3[2].1 - r3[2].0];
    let mut out = Vec::with_capacity(s[0] * s[1] * s[2]);
    for z in r3[0].0..r3[0].1 {
        for y in r3[1].0..r3[1].1 {
            let base = (z * shape[1] + y) * shape[2];
            out.extend_from_slice(&data[base + r3[2].0..base + r3[2].1]);
        }
    }
    Ok((out, s))
}

/// The library's scoring options for these arguments.
pub fn options(a: &Args) -> Result<ScoreOptions> {
    Ok(ScoreOptions {
        gt_is_mask: if a.gt_mask {
            Some(true)
        } else if a.gt_labels {
            Some(false)
        } else {
            None
        },
        mask_connectivity: Connectivity::from_number(a.mask_connectivity)?,
    })
}

/// The contingency table of two Zarr label volumes, slab by slab; `None` when they are not
/// both Zarr or fit in memory without --stream.
fn streamed(a: &Args) -> Result<Option<grainbreak_segment::score::Contingency>> {
    use grainbreak_volume::io::zarr::{is_zarr, ZarrLabels};
    if !(is_zarr(&a.pred) && is_zarr(&a.gt)) {
        if a.stream {
            bail!("--stream compares two Zarr label volumes");
        }
        return Ok(None);
    }
    let (p, g) = (ZarrLabels::open(&a.pred)?, ZarrLabels::open(&a.gt)?);
    let bytes = p.shape.iter().map(|&d| d as u128).product::<u128>() * 8;
    let over = bytes > u128::from(grainbreak_volume::budget::memory_limit());
    if !(a.stream || over) {
        return Ok(None);
    }
    if a.slice.is_some() || a.gt_crop.is_some() || a.gt_mask {
        bail!("--slice, --gt-crop and --gt-mask are not available when comparing slab by slab");
    }
    if p.shape != g.shape {
        bail!(
            "prediction {:?} and ground truth {:?} differ in shape (z, y, x)",
            p.shape,
            g.shape
        );
    }
    let s = p.shape;
    let h = p.slab_height();
    let pb = common::progress(s[0] as u64, "score", a.json);
    let mut parts = Vec::new();
    let mut z0 = 0;
    while z0 < s[0] {
        let z1 = (z0 + h).min(s[0]) - 1;
        let hi = [z1, s[1] - 1, s[2] - 1];
        let (ps, gs) = (p.read_box([z0, 0, 0], hi)?, g.read_box([z0, 0, 0], hi)?);
        parts.push(grainbreak_segment::score::contingency(&ps, &gs)?);
        // Merge as we go: the table of a slab is small, the slabs' labels are not kept.
        if parts.len() >= 8 {
            let m = grainbreak_segment::score::merge_contingency(parts.drain(..));
            parts.push(m);
        }
        pb.inc((z1 + 1 - z0) as u64);
        z0 = z1 + 1;
    }
    pb.finish_and_clear();
    Ok(Some(grainbreak_segment::score::merge_contingency(parts)))
}

pub fn run(a: Args) -> Result<()> {
    if let Some(t) = streamed(&a)? {
        let s = grainbreak_segment::score::score_table(&t, false);
        return print_score(&a, &s);
    }
    let pred = load_labels(&a.pred, &a.input)?;
    let gt = load_labels(&a.gt, &InputArgs::default())?;
    let (mut g, mut gs) = (gt.data().to_vec(), gt.shape());
    drop(gt);
    if let Some(c) = &a.gt_crop {
        (g, gs) = crop(&g, gs, &parse_ranges(c)?)?;
    }
    let (p, ps) = (pred.data(), pred.shape());
    let (p, ps, g, gs) = match a.slice {
        Some(z) => {
            let (p2, s2) = slice_z(p, ps, z)?;
            let (g2, gs2) = if gs[0] == 1 {
                (g, gs)
            } else {
                slice_z(&g, gs, z)?
            };
            (p2, s2, g2, gs2)
        }
        None => (p.to_vec(), ps, g, gs),
    };
    if ps != gs {
        bail!("prediction {:?} and ground truth {:?} differ in shape (z, y, x); use --slice / --gt-crop", ps, gs);
    }
    let opts = options(&a)?;
    let s = score(&p, &g, ps, opts)?;
    print_score(&a, &s)
}

fn print_score(a: &Args, s: &grainbreak_segment::score::Score) -> Result<()> {
    if a.json {
        let mut v = serde_json::to_value(s)?;
        v["pred"] = a.pred.display().to_string().into();
        v["gt"] = a.gt.display().to_string().into();
        v["slice"] = serde_json::to_value(a.slice)?;
        println!("{v}");
    } else {
        let f = |o: Option<f64>| o.map(|v| format!("{v:.4}")).unwrap_or_else(|| "n/a".into());
        println!(
            "{} predicted vs {} ground-truth grains{} (count error {:+})",
            s.n_pred,
            s.n_gt,
            if s.gt_is_mask {
                " (components of a mask)"
            } else {
                ""
            },
            s.count_error
        );
        println!("  ARI                 {:.4}", s.ari);
        println!("  mean best IoU       {}", f(s.mean_iou));
        println!(
            "  IoU > 0.5 / > 0.9   {} / {}",
            f(s.frac_iou_gt_05),
            f(s.frac_iou_gt_09)
        );
        println!(
            "  SA50 / mSA / F1@0.5 {:.4} / {:.4} / {:.4}",
            s.sa50, s.msa, s.f1_50
        );
        println!(
            "  VI split / merge    {:.4} / {:.4} bits",
            s.vi_split, s.vi_merge
        );
        println!("  split / merged      {} / {}", s.n_split, s.n_merged);
        println!(
            "  foreground accuracy {:.2} %",
            s.foreground_accuracy * 100.0
        );
    }
    Ok(())
}
