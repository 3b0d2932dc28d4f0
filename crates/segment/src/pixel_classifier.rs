//! Supervised foreground (grain vs pore) classification from a user's own annotated slices:
//! the ilastik pixel-classification / Trainable Weka Segmentation approach (Berg et al. 2019,
//! Nature Methods 16, 1226; Arganda-Carreras et al. 2017, Bioinformatics 33, 2424).
//!
//! Why: a global threshold puts the grain boundary at one grey level, but hand annotations
//! follow their author's convention (the partial-volume rim counted as grain, narrow gaps
//! filled or drawn, ...), which no single level reproduces (crate README, "Real sand"). A
//! classifier trained on a few annotated slices learns that convention from local image
//! features ([`crate::features`]) and applies it to every voxel; the rest of the pipeline
//! (fill holes, EDT, markers, watershed) is unchanged.
//!
//! Grey normalisation: the grey volume is mapped linearly so that its 1st and 99th
//! percentiles become 0 and 1 (no clipping), recomputed on every volume the model is applied
//! to, so the model survives a change of gain or offset between scans of one set-up; the
//! training window is recorded in the model for reference.
//!
//! Memory: features are computed and classified tile by tile (each tile grown by the filter
//! halo, see [`crate::features::features_of_region`]), so the extra memory is about
//! `8 x n_features` bytes per voxel of one tile (the tile size is chosen for about
//! [`TILE_VOXELS`] voxels), not of the volume.

use crate::error::{Result, SegmentError};
use crate::features::{check_bank, default_bank, features_of_region, Feature, Region};
use crate::forest::{fit, ForestParams, RandomForest, SplitMix64};
use crate::grey::{check_finite, Grey};
use crate::grid::{check_shape, check_spacing, Shape};
use crate::normalize::percentile;
use std::path::Path;

/// Model file format name.
pub const FORMAT: &str = "grainbreak-fg-model";
/// Model file format version.
pub const VERSION: u32 = 1;
/// Core voxels per tile when classifying a volume: features and their row-major copy take
/// 8 bytes per feature per voxel of a tile, 1.3 GB with the default bank (40 features) at
/// 2^22 voxels, which holds the 96 x 192 x 192 furan-sand crop in one tile.
pub const TILE_VOXELS: usize = 1 << 22;

/// Label of a training pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Annotation {
    /// Not annotated: not used for training.
    Unlabelled,
    /// Pore / background.
    Pore,
    /// Grain / foreground.
    Grain,
}

/// One annotated z-plane of the volume: `labels` holds `ny * nx` annotations in C order.
#[derive(Clone, Debug)]
pub struct AnnotatedSlice {
    /// Plane index in the volume.
    pub z: usize,
    /// Annotation per pixel of the plane.
    pub labels: Vec<Annotation>,
}

/// Grey normalisation stored with the model.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalisation {
    /// Percentile mapped to 0.
    pub low_percentile: f64,
    /// Percentile mapped to 1.
    pub high_percentile: f64,
    /// The window (grey values at those percentiles) of the training volume, for reference.
    pub training_window: (f64, f64),
}

/// What training saw, for the record.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainingInfo {
    /// Annotated planes used.
    pub slices: Vec<usize>,
    /// Samples used (after any subsampling).
    pub n_samples: usize,
    /// Fraction of grain among them.
    pub grain_fraction: f64,
    /// Volume shape and spacing (metres) of the training volume.
    pub shape: Shape,
    /// Voxel spacing of the training volume, metres.
    pub spacing_m: [f64; 3],
}

/// A trained foreground model: the file format (JSON).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FgModel {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// Grey normalisation.
    pub normalisation: Normalisation,
    /// The feature bank, in the column order of the forest.
    pub features: Vec<Feature>,
    /// Probability above which a voxel is grain.
    pub probability_threshold: f32,
    /// Training record.
    pub training: TrainingInfo,
    /// The classifier.
    pub forest: RandomForest,
}

/// Training options.
#[derive(Clone, Debug)]
pub struct TrainParams {
    /// Feature bank (default [`default_bank`]).
    pub features: Vec<Feature>,
    /// Forest parameters.
    pub forest: ForestParams,
    /// At most this many annotated pixels are used (a seeded random subset beyond it).
    pub max_samples: usize,
    /// Percentile window of the grey normalisation.
    pub percentiles: (f64, f64),
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            features: default_bank(),
            forest: ForestParams::default(),
            max_samples: 500_000,
            percentiles: (1.0, 99.0),
        }
    }
}

fn bad(name: &'static str, reason: String) -> SegmentError {
    SegmentError::InvalidParameter { name, reason }
}

/// The normalisation window of a volume: its `p` percentiles.
fn window<T: Grey>(grey: &[T], p: (f64, f64)) -> Result<(f64, f64)> {
    if !((0.0..=100.0).contains(&p.0) && p.0 < p.1 && p.1 <= 100.0) {
        return Err(bad(
            "percentiles",
            format!("{p:?}: need 0 <= low < high <= 100"),
        ));
    }
    let lo = percentile(grey, p.0)?;
    let hi = percentile(grey, p.1)?;
    if hi <= lo {
        return Err(SegmentError::Constant(lo));
    }
    Ok((lo, hi))
}

/// Trains a model on the annotated planes of `grey`.
pub fn train<T: Grey>(
    grey: &[T],
    shape: Shape,
    spacing: [f64; 3],
    slices: &[AnnotatedSlice],
    params: &TrainParams,
) -> Result<FgModel> {
    check_shape(grey.len(), shape)?;
    check_spacing(spacing)?;
    check_finite(grey)?;
    check_bank(&params.features)?;
    if slices.is_empty() {
        return Err(bad("annotations", "no annotated slice".into()));
    }
    let plane = shape[1] * shape[2];
    let mut seen = Vec::new();
    for s in slices {
        if s.z >= shape[0] {
            return Err(bad(
                "annotations",
                format!("slice {} outside the volume's {} planes", s.z, shape[0]),
            ));
        }
        if s.labels.len() != plane {
            return Err(bad(
                "annotations",
                format!(
                    "slice {}: {} labels for a {} x {} plane",
                    s.z,
                    s.labels.len(),
                    shape[1],
                    shape[2]
                ),
            ));
        }
        if seen.contains(&s.z) {
            return Err(bad("annotations", format!("slice {} given twice", s.z)));
        }
        seen.push(s.z);
    }
    if params.max_samples == 0 {
        return Err(bad("max_samples", "must be at least 1".into()));
    }
    let win = window(grey, params.percentiles)?;
    let scale = 1.0 / (win.1 - win.0);
    let norm = move |v: f64| ((v - win.0) * scale) as f32;
    // Annotated pixels (slice, pixel), in slice order as given, then raster order.
    let mut picks: Vec<(usize, usize)> = Vec::new();
    for (k, s) in slices.iter().enumerate() {
        for (i, a) in s.labels.iter().enumerate() {
            if *a != Annotation::Unlabelled {
                picks.push((k, i));
            }
        }
    }
    if picks.is_empty() {
        return Err(bad("annotations", "no annotated pixel".into()));
    }
    if picks.len() > params.max_samples {
        // Seeded partial Fisher-Yates, then back to the original order.
        let mut r = SplitMix64::new(params.forest.seed ^ 0x5EED);
        for k in 0..params.max_samples {
            let j = k + r.below(picks.len() - k);
            picks.swap(k, j);
        }
        picks.truncate(params.max_samples);
        picks.sort_unstable();
    }
    let nf = params.features.len();
    let mut x = vec![0f32; picks.len() * nf];
    let mut y = vec![false; picks.len()];
    // Row of the first pick of every slice (picks are sorted by slice, then pixel).
    let mut first = vec![picks.len(); slices.len() + 1];
    for (r, p) in picks.iter().enumerate().rev() {
        first[p.0] = r;
    }
    for k in (0..slices.len()).rev() {
        first[k] = first[k].min(first[k + 1]);
    }
    // Annotated planes closer than two filter halos share one feature region: computing the
    // planes between them is cheaper than computing each plane's halo twice. The training
    // rows are the same either way (tiles are exact), in the same order.
    let hz = crate::features::halo(&params.features, spacing)[0];
    let mut by_z: Vec<usize> = (0..slices.len()).collect();
    by_z.sort_by_key(|&k| slices[k].z);
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for k in by_z {
        match groups.last_mut() {
            Some(g) if slices[k].z - slices[*g.last().unwrap_or(&k)].z <= 2 * hz + 1 => g.push(k),
            _ => groups.push(vec![k]),
        }
    }
    let mut filled = 0;
    for g in &groups {
        let z_lo = slices[g[0]].z;
        let z_hi = slices[g[g.len() - 1]].z + 1;
        // Tile in y so a very large plane does not need all features at once.
        let rows_per_tile = (TILE_VOXELS / (shape[2] * (z_hi - z_lo))).clamp(1, shape[1]);
        let mut next: Vec<usize> = g.iter().map(|&k| first[k]).collect();
        let mut y0 = 0;
        while y0 < shape[1] {
            let y1 = (y0 + rows_per_tile).min(shape[1]);
            let any = g
                .iter()
                .zip(&next)
                .any(|(&k, &r)| r < first[k + 1] && picks[r].1 < y1 * shape[2]);
            if any {
                let f = features_of_region(
                    grey,
                    shape,
                    spacing,
                    &params.features,
                    Region {
                        start: [z_lo, y0, 0],
                        end: [z_hi, y1, shape[2]],
                    },
                    norm,
                )?;
                let tile_plane = (y1 - y0) * shape[2];
                for (gi, &k) in g.iter().enumerate() {
                    let s = &slices[k];
                    while next[gi] < first[k + 1] && picks[next[gi]].1 < y1 * shape[2] {
                        let row = next[gi];
                        let i = picks[row].1;
                        let j = (s.z - z_lo) * tile_plane + (i - y0 * shape[2]);
                        for (c, col) in f.iter().enumerate() {
                            x[row * nf + c] = col[j];
                        }
                        y[row] = s.labels[i] == Annotation::Grain;
                        next[gi] += 1;
                        filled += 1;
                    }
                }
            }
            y0 = y1;
        }
    }
    debug_assert_eq!(filled, picks.len());
    let n1 = y.iter().filter(|&&v| v).count();
    let forest = fit(&x, nf, &y, &params.forest)?;
    Ok(FgModel {
        format: FORMAT.into(),
        version: VERSION,
        normalisation: Normalisation {
            low_percentile: params.percentiles.0,
            high_percentile: params.percentiles.1,
            training_window: win,
        },
        features: params.features.clone(),
        probability_threshold: 0.5,
        training: TrainingInfo {
            slices: slices.iter().map(|s| s.z).collect(),
            n_samples: y.len(),
            grain_fraction: n1 as f64 / y.len() as f64,
            shape,
            spacing_m: spacing,
        },
        forest,
    })
}

impl FgModel {
    /// Checks everything a hand-edited or damaged file could get wrong.
    pub fn validate(&self) -> Result<()> {
        if self.format != FORMAT {
            return Err(bad(
                "model",
                format!("format `{}` is not `{FORMAT}`", self.format),
            ));
        }
        if self.version != VERSION {
            return Err(bad(
                "model",
                format!(
                    "format version {} is not supported (this build reads version {VERSION})",
                    self.version
                ),
            ));
        }
        check_bank(&self.features)?;
        let n = &self.normalisation;
        let (lo, hi) = (n.low_percentile, n.high_percentile);
        if !((0.0..=100.0).contains(&lo) && lo < hi && hi <= 100.0) {
            return Err(bad("model", "bad normalisation percentiles".into()));
        }
        if !(self.probability_threshold >= 0.0 && self.probability_threshold < 1.0) {
            return Err(bad("model", "probability threshold outside [0, 1)".into()));
        }
        if self.forest.n_features != self.features.len() {
            return Err(bad(
                "model",
                format!(
                    "the forest reads {} features but the bank lists {}",
                    self.forest.n_features,
                    self.features.len()
                ),
            ));
        }
        self.forest.validate()
    }

    /// Writes the model as JSON, atomically (a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> std::result::Result<(), String> {
        let text = serde_json::to_vec(self).map_err(|e| e.to_string())?;
        grainbreak_volume::atomic::write_atomic_bytes(path, &text).map_err(|e| e.to_string())
    }

    /// Reads and validates a model file; a truncated, foreign or damaged file is an error that
    /// says which.
    pub fn load(path: &Path) -> std::result::Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::from_json(&bytes).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses and validates a model from JSON bytes.
    pub fn from_json(bytes: &[u8]) -> std::result::Result<Self, String> {
        let m: FgModel = serde_json::from_slice(bytes).map_err(|e| {
            if e.is_eof() {
                format!("not a complete foreground model (file truncated?): {e}")
            } else {
                format!("not a grainbreak foreground model: {e}")
            }
        })?;
        m.validate().map_err(|e| e.to_string())?;
        Ok(m)
    }

    /// Grain probability of every voxel of `grey` (f32, C order).
    pub fn predict_proba<T: Grey>(
        &self,
        grey: &[T],
        shape: Shape,
        spacing: [f64; 3],
    ) -> Result<Vec<f32>> {
        self.predict_proba_tiled(grey, shape, spacing, TILE_VOXELS)
    }

    /// Checks the input and the model, and returns the model's grey normalisation for this
    /// volume (its percentile window mapped to [0, 1]), shared by every prediction path.
    fn checked_normalisation<T: Grey>(
        &self,
        grey: &[T],
        shape: Shape,
        spacing: [f64; 3],
    ) -> Result<impl Fn(f64) -> f32 + Copy + Send + Sync> {
        check_shape(grey.len(), shape)?;
        check_spacing(spacing)?;
        check_finite(grey)?;
        self.validate()?;
        let win = window(
            grey,
            (
                self.normalisation.low_percentile,
                self.normalisation.high_percentile,
            ),
        )?;
        let scale = 1.0 / (win.1 - win.0);
        Ok(move |v: f64| ((v - win.0) * scale) as f32)
    }

    /// [`FgModel::predict_proba`] with tiles of about `tile_voxels` core voxels (the result
    /// does not depend on it).
    pub fn predict_proba_tiled<T: Grey>(
        &self,
        grey: &[T],
        shape: Shape,
        spacing: [f64; 3],
        tile_voxels: usize,
    ) -> Result<Vec<f32>> {
        let norm = self.checked_normalisation(grey, shape, spacing)?;
        let [nz, ny, nx] = shape;
        let nf = self.features.len();
        let mut prob = vec![0f32; grey.len()];
        // Tiles: start from the whole volume and halve the longest core side until a tile
        // holds at most `tile_voxels` core voxels: near-cubic tiles keep the halo overhead
        // small (a 90 x 1400 x 1400 scan gets 90 x 175 x 175 cores, 1.5x the voxels with
        // the halo), and a volume that fits is one tile with no halo at all.
        let mut t = shape;
        while t.iter().product::<usize>() > tile_voxels.max(1) {
            let a = (0..3).max_by_key(|&a| (t[a], a)).unwrap_or(0);
            if t[a] == 1 {
                break;
            }
            t[a] = t[a].div_ceil(2);
        }
        for z0 in (0..nz).step_by(t[0]) {
            for y0 in (0..ny).step_by(t[1]) {
                for x0 in (0..nx).step_by(t[2]) {
                    let core = Region {
                        start: [z0, y0, x0],
                        end: [
                            (z0 + t[0]).min(nz),
                            (y0 + t[1]).min(ny),
                            (x0 + t[2]).min(nx),
                        ],
                    };
                    let f = features_of_region(grey, shape, spacing, &self.features, core, norm)?;
                    let n = core.len();
                    let mut rows = vec![0f32; n * nf];
                    {
                        use rayon::prelude::*;
                        rows.par_chunks_mut(nf * 1024)
                            .enumerate()
                            .for_each(|(b, chunk)| {
                                for (k, r) in chunk.chunks_mut(nf).enumerate() {
                                    let i = b * 1024 + k;
                                    for (c, col) in f.iter().enumerate() {
                                        r[c] = col[i];
                                    }
                                }
                            });
                    }
                    drop(f);
                    let mut p = vec![0f32; n];
                    self.forest.predict_proba(&rows, &mut p)?;
                    let cs = core.shape();
                    for z in 0..cs[0] {
                        for y in 0..cs[1] {
                            let dst = ((z0 + z) * ny + y0 + y) * nx + x0;
                            let src = (z * cs[1] + y) * cs[2];
                            prob[dst..dst + cs[2]].copy_from_slice(&p[src..src + cs[2]]);
                        }
                    }
                }
            }
        }
        Ok(prob)
    }

    /// Grain probability of the voxels of `region` only (C order within the region), with the
    /// grey normalisation of the whole volume: equal to the same voxels of
    /// [`FgModel::predict_proba`], at the cost of the region (plus its filter halo). For
    /// checking a model on a few annotated planes of a large scan.
    pub fn predict_proba_region<T: Grey>(
        &self,
        grey: &[T],
        shape: Shape,
        spacing: [f64; 3],
        region: Region,
    ) -> Result<Vec<f32>> {
        let norm = self.checked_normalisation(grey, shape, spacing)?;
        let f = features_of_region(grey, shape, spacing, &self.features, region, norm)?;
        let nf = self.features.len();
        let n = region.len();
        let mut rows = vec![0f32; n * nf];
        for (i, r) in rows.chunks_mut(nf).enumerate() {
            for (c, col) in f.iter().enumerate() {
                r[c] = col[i];
            }
        }
        drop(f);
        let mut p = vec![0f32; n];
        self.forest.predict_proba(&rows, &mut p)?;
        Ok(p)
    }

    /// Grain mask of every voxel: probability above [`FgModel::probability_threshold`].
    pub fn predict_mask<T: Grey>(
        &self,
        grey: &[T],
        shape: Shape,
        spacing: [f64; 3],
    ) -> Result<Vec<bool>> {
        let t = self.probability_threshold;
        Ok(self
            .predict_proba(grey, shape, spacing)?
            .into_iter()
            .map(|p| p > t)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureKind;

    /// Bright balls on a dark background with a smooth rim; annotated as grain out to
    /// radius `r_ann` (wider than the grey level's half-way radius, as a hand annotator who
    /// counts the rim would draw).
    fn scene(r_ann: f64) -> (Vec<u8>, Shape, Vec<bool>) {
        let shape = [12, 48, 48];
        let centres = [(6.0, 14.0, 14.0), (6.0, 34.0, 30.0), (6.0, 14.0, 36.0)];
        let mut g = Vec::new();
        let mut truth = Vec::new();
        for z in 0..shape[0] {
            for y in 0..shape[1] {
                for x in 0..shape[2] {
                    let d = centres
                        .iter()
                        .map(|c| {
                            ((z as f64 - c.0).powi(2)
                                + (y as f64 - c.1).powi(2)
                                + (x as f64 - c.2).powi(2))
                            .sqrt()
                        })
                        .fold(f64::INFINITY, f64::min);
                    // Edge at radius 8, blurred over about 2 voxels.
                    let v = 60.0 + 120.0 / (1.0 + ((d - 8.0) / 0.8).exp());
                    g.push(v.round() as u8);
                    truth.push(d <= r_ann);
                }
            }
        }
        (g, shape, truth)
    }

    fn small_params() -> TrainParams {
        TrainParams {
            features: default_bank()
                .into_iter()
                .filter(|f| f.scale <= 1.6)
                .collect(),
            forest: ForestParams {
                n_trees: 20,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    #[test]
    fn learns_an_annotation_convention_a_threshold_cannot() {
        // Annotated out to radius 9.5 (grey half-way level at 8): train on planes 4 and 8,
        // predict plane 6 (the centre plane of the balls), which must match the annotation.
        let (g, shape, truth) = scene(9.5);
        let plane = shape[1] * shape[2];
        let ann = |z: usize| AnnotatedSlice {
            z,
            labels: truth[z * plane..(z + 1) * plane]
                .iter()
                .map(|&t| {
                    if t {
                        Annotation::Grain
                    } else {
                        Annotation::Pore
                    }
                })
                .collect(),
        };
        let m = train(&g, shape, [1.0; 3], &[ann(4), ann(8)], &small_params()).unwrap();
        let mask = m.predict_mask(&g, shape, [1.0; 3]).unwrap();
        let z = 6;
        let wrong = (z * plane..(z + 1) * plane)
            .filter(|&i| mask[i] != truth[i])
            .count();
        // A half-way threshold gets the whole rim band (about 3 x 2 pi x 8.75 x 1.5 = 250
        // pixels) wrong.
        let half: Vec<bool> = g.iter().map(|&v| v as f64 > 120.0).collect();
        let wrong_half = (z * plane..(z + 1) * plane)
            .filter(|&i| half[i] != truth[i])
            .count();
        assert!(wrong_half > 150, "{wrong_half}");
        assert!(
            wrong < wrong_half / 5,
            "classifier {wrong} vs threshold {wrong_half}"
        );
    }

    #[test]
    fn model_file_round_trip_and_damage() {
        let (g, shape, truth) = scene(8.0);
        let plane = shape[1] * shape[2];
        let labels: Vec<Annotation> = truth[6 * plane..7 * plane]
            .iter()
            .enumerate()
            // Sparse annotation: every third pixel, the rest unlabelled.
            .map(|(i, &t)| {
                if i % 3 != 0 {
                    Annotation::Unlabelled
                } else if t {
                    Annotation::Grain
                } else {
                    Annotation::Pore
                }
            })
            .collect();
        let p = TrainParams {
            forest: ForestParams {
                n_trees: 5,
                ..Default::default()
            },
            ..small_params()
        };
        let m = train(&g, shape, [1.0; 3], &[AnnotatedSlice { z: 6, labels }], &p).unwrap();
        assert_eq!(m.training.n_samples, plane.div_ceil(3));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        m.save(&path).unwrap();
        let back = FgModel::load(&path).unwrap();
        assert_eq!(back, m);
        assert_eq!(
            back.predict_proba(&g, shape, [1.0; 3]).unwrap(),
            m.predict_proba(&g, shape, [1.0; 3]).unwrap()
        );
        let bytes = std::fs::read(&path).unwrap();
        let e = FgModel::from_json(&bytes[..bytes.len() / 2]).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
        let e = FgModel::from_json(b"{\"format\": 3}").unwrap_err();
        assert!(e.contains("not a grainbreak foreground model"), "{e}");
        let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        v["version"] = 99.into();
        let e = FgModel::from_json(&serde_json::to_vec(&v).unwrap()).unwrap_err();
        assert!(e.contains("version 99"), "{e}");
        let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        v["features"].as_array_mut().unwrap().pop();
        let e = FgModel::from_json(&serde_json::to_vec(&v).unwrap()).unwrap_err();
        assert!(e.contains("features"), "{e}");
        assert!(FgModel::load(&dir.path().join("missing.json")).is_err());
    }

    #[test]
    fn prediction_is_the_same_in_tiles_and_threads() {
        let (g, shape, truth) = scene(8.0);
        let plane = shape[1] * shape[2];
        let ann = AnnotatedSlice {
            z: 6,
            labels: truth[6 * plane..7 * plane]
                .iter()
                .map(|&t| {
                    if t {
                        Annotation::Grain
                    } else {
                        Annotation::Pore
                    }
                })
                .collect(),
        };
        let p = TrainParams {
            features: vec![
                Feature {
                    kind: FeatureKind::Gaussian,
                    scale: 1.0,
                },
                Feature {
                    kind: FeatureKind::GradientMagnitude,
                    scale: 1.0,
                },
            ],
            forest: ForestParams {
                n_trees: 8,
                ..Default::default()
            },
            ..Default::default()
        };
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| {
                    let m = train(&g, shape, [1.0; 3], std::slice::from_ref(&ann), &p).unwrap();
                    let pr = m.predict_proba(&g, shape, [1.0; 3]).unwrap();
                    // Small tiles cut in every axis: the same probabilities.
                    for tile in [480, 1000, 3000] {
                        let tiled = m.predict_proba_tiled(&g, shape, [1.0; 3], tile).unwrap();
                        assert_eq!(pr, tiled, "tile {tile}");
                    }
                    // And one region alone.
                    let reg = Region {
                        start: [5, 10, 3],
                        end: [7, 30, 40],
                    };
                    let part = m.predict_proba_region(&g, shape, [1.0; 3], reg).unwrap();
                    let mut k = 0;
                    for z in 5..7 {
                        for y in 10..30 {
                            for x in 3..40 {
                                assert_eq!(part[k], pr[(z * 48 + y) * 48 + x]);
                                k += 1;
                            }
                        }
                    }
                    (m, pr)
                })
        };
        let (m1, p1) = run(1);
        let (m2, p2) = run(2);
        assert_eq!(m1, m2);
        assert_eq!(p1, p2);
    }

    #[test]
    fn bad_annotations_are_errors() {
        let (g, shape, _) = scene(8.0);
        let plane = shape[1] * shape[2];
        let p = small_params();
        let all = |a: Annotation, z: usize| AnnotatedSlice {
            z,
            labels: vec![a; plane],
        };
        assert!(train(&g, shape, [1.0; 3], &[], &p).is_err());
        assert!(train(&g, shape, [1.0; 3], &[all(Annotation::Grain, 40)], &p).is_err());
        assert!(train(&g, shape, [1.0; 3], &[all(Annotation::Unlabelled, 1)], &p).is_err());
        // One class only.
        assert!(train(&g, shape, [1.0; 3], &[all(Annotation::Grain, 1)], &p).is_err());
        let short = AnnotatedSlice {
            z: 1,
            labels: vec![Annotation::Pore; 5],
        };
        assert!(train(&g, shape, [1.0; 3], &[short], &p).is_err());
        let twice = [all(Annotation::Grain, 1), all(Annotation::Pore, 1)];
        assert!(train(&g, shape, [1.0; 3], &twice, &p).is_err());
        assert!(train(
            &vec![7u8; g.len()],
            shape,
            [1.0; 3],
            &[all(Annotation::Grain, 1)],
            &p
        )
        .is_err());
    }
}
