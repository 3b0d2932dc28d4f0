//! `grainbreak fg-train`: train a foreground (grain vs pore) classifier on annotated slices of
//! a grey volume, for `grainbreak segment --fg-model` (see crates/segment/README.md, "Matching
//! hand annotations").

use super::common::{self, InputArgs};
use anyhow::{bail, Context, Result};
use grainbreak_segment::forest::ForestParams;
use grainbreak_segment::grey::Grey;
use grainbreak_segment::pixel_classifier::{
    train, AnnotatedSlice, Annotation, FgModel, TrainParams,
};
use grainbreak_volume::{AnyVolume, Volume};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Grey volume the annotations were drawn on (any format `segment` reads).
    pub volume: PathBuf,
    /// An annotated plane as Z=MASK: MASK is a 2D image (PNG, TIFF, ...) of plane Z of the
    /// volume, non-zero = grain, 0 = pore (or --unlabelled); a 3D MASK volume gives its own
    /// plane Z (e.g. a label volume of the same scan). Repeat for several planes.
    #[arg(long = "mask", value_name = "Z=MASK", required = true)]
    pub masks: Vec<String>,
    /// Cut every mask to Y0:Y1,X0:X1 first, when the masks are of the full scan and the
    /// volume is a crop of it (e.g. 160:352,160:352).
    #[arg(long, value_name = "Y0:Y1,X0:X1")]
    pub mask_crop: Option<String>,
    /// Mask value meaning "not annotated" (sparse annotation, as ilastik's brush strokes).
    #[arg(long, value_name = "V")]
    pub unlabelled: Option<u32>,
    /// Output model file (JSON), written atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// Trees in the random forest.
    #[arg(long, default_value_t = 100)]
    pub trees: usize,
    /// Minimum samples per leaf.
    #[arg(long, default_value_t = 5)]
    pub min_leaf: usize,
    /// Seed of the forest.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Use at most this many annotated pixels (a seeded random subset beyond).
    #[arg(long, default_value_t = 500_000)]
    pub max_samples: usize,
    #[command(flatten)]
    pub input: InputArgs,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn parse_crop(s: &str) -> Result<[(usize, usize); 2]> {
    let r: Vec<(usize, usize)> = s
        .split(',')
        .map(|r| {
            let (a, b) = r
                .split_once(':')
                .with_context(|| format!("--mask-crop range `{r}`: use START:END"))?;
            let (a, b) = (a.trim().parse::<usize>()?, b.trim().parse::<usize>()?);
            if b <= a {
                bail!("--mask-crop range `{r}` is empty");
            }
            Ok((a, b))
        })
        .collect::<Result<_>>()?;
    match r.as_slice() {
        [y, x] => Ok([*y, *x]),
        _ => bail!("--mask-crop needs Y0:Y1,X0:X1"),
    }
}

fn load_slice(spec: &str, a: &Args, plane: [usize; 2]) -> Result<AnnotatedSlice> {
    let (z, path) = spec
        .split_once('=')
        .with_context(|| format!("--mask `{spec}`: use Z=PATH, e.g. 0=masks_gt_CT001.png"))?;
    let z: usize = z
        .trim()
        .parse()
        .with_context(|| format!("--mask `{spec}`: plane `{z}` is not a number"))?;
    let (v, _) = grainbreak_volume::io::read_volume_with_source(
        std::path::Path::new(path),
        &InputArgs::default().read_options()?,
    )
    .with_context(|| format!("reading mask {path}"))?;
    let m = v
        .into_labels()
        .with_context(|| format!("{path}: not an integer mask"))?;
    let s = m.shape();
    // A 2D image is the plane itself; a 3D volume (e.g. a label volume of the same scan)
    // gives its plane Z.
    let plane_of = if s[0] == 1 { 0 } else { z };
    if plane_of >= s[0] {
        bail!("{path}: plane {z} outside its {} planes", s[0]);
    }
    let n2 = s[1] * s[2];
    let (mut data, mut ny, mut nx) = (
        m.data()[plane_of * n2..(plane_of + 1) * n2].to_vec(),
        s[1],
        s[2],
    );
    if let Some(c) = &a.mask_crop {
        let [(y0, y1), (x0, x1)] = parse_crop(c)?;
        if y1 > ny || x1 > nx {
            bail!("--mask-crop {c} exceeds the {ny} x {nx} mask {path}");
        }
        let mut out = Vec::with_capacity((y1 - y0) * (x1 - x0));
        for y in y0..y1 {
            out.extend_from_slice(&data[y * nx + x0..y * nx + x1]);
        }
        (data, ny, nx) = (out, y1 - y0, x1 - x0);
    }
    if [ny, nx] != plane {
        bail!(
            "{path}: mask of {ny} x {nx} pixels for planes of {} x {} (use --mask-crop for masks of the full scan)",
            plane[0],
            plane[1]
        );
    }
    let labels = data
        .iter()
        .map(|&v| {
            if Some(v) == a.unlabelled {
                Annotation::Unlabelled
            } else if v != 0 {
                Annotation::Grain
            } else {
                Annotation::Pore
            }
        })
        .collect();
    Ok(AnnotatedSlice { z, labels })
}

fn train_typed<T: Grey + grainbreak_volume::Voxel>(
    v: &Volume<T>,
    slices: &[AnnotatedSlice],
    p: &TrainParams,
) -> Result<FgModel> {
    Ok(train(v.data(), v.shape(), v.spacing_m(), slices, p)?)
}

pub fn run(a: Args) -> Result<()> {
    let t0 = Instant::now();
    common::refuse_overwrite(&[&a.volume], &[&a.out])?;
    let (vol, _) = common::load(&a.volume, &a.input)?;
    let shape = vol.shape();
    let slices = a
        .masks
        .iter()
        .map(|s| load_slice(s, &a, [shape[1], shape[2]]))
        .collect::<Result<Vec<_>>>()?;
    let t_read = t0.elapsed().as_secs_f64();
    let p = TrainParams {
        forest: ForestParams {
            n_trees: a.trees,
            min_samples_leaf: a.min_leaf,
            seed: a.seed,
            ..Default::default()
        },
        max_samples: a.max_samples,
        ..Default::default()
    };
    let t1 = Instant::now();
    let model = match &vol {
        AnyVolume::U8(v) => train_typed(v, &slices, &p)?,
        AnyVolume::U16(v) => train_typed(v, &slices, &p)?,
        AnyVolume::U32(v) => train_typed(v, &slices, &p)?,
        AnyVolume::F32(v) => train_typed(v, &slices, &p)?,
    };
    let t_train = t1.elapsed().as_secs_f64();
    model
        .save(&a.out)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("writing {}", a.out.display()))?;
    let json = serde_json::json!({
        "volume": a.volume.display().to_string(),
        "model": a.out.display().to_string(),
        "slices": model.training.slices,
        "n_samples": model.training.n_samples,
        "grain_fraction": model.training.grain_fraction,
        "n_features": model.features.len(),
        "n_trees": model.forest.trees.len(),
        "n_nodes": model.forest.n_nodes(),
        "training_window": model.normalisation.training_window,
        "read_s": t_read,
        "train_s": t_train,
        "total_s": t0.elapsed().as_secs_f64(),
        "threads": rayon::current_num_threads(),
    });
    if a.json {
        println!("{json}");
    } else {
        println!(
            "model {} from {} annotated pixels on planes {:?} (grain {:.1} %): {} features, {} trees, {} nodes; trained in {:.2} s",
            a.out.display(),
            model.training.n_samples,
            model.training.slices,
            model.training.grain_fraction * 100.0,
            model.features.len(),
            model.forest.trees.len(),
            model.forest.n_nodes(),
            t_train
        );
    }
    Ok(())
}
