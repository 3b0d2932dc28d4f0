//! The study's results as plain data: what the runner produces and what the tables, figures
//! and report consume. SI units throughout (m, m^2, m^3, N, Pa, s).

use serde::{Deserialize, Deserializer, Serialize};

/// JSON has no NaN: serde_json writes it as `null`. Read `null` back as NaN, so results with
/// undefined values (no convex hull, a fit that failed) survive a save/load round trip (resume).
fn nan_or_f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One force–displacement curve: platen closure (m) against platen force (N).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Curve {
    /// Platen closure of each point (m).
    pub displacement_m: Vec<f64>,
    /// Platen force of each point (N).
    pub force_n: Vec<f64>,
    /// Index of the catastrophic splitting peak (the failure), if one was detected.
    pub peak_index: Option<usize>,
    /// Free text: what the curve is (grain label, loading rate, lab test name).
    pub name: String,
}

/// Shape and size of one grain or fragment.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Morphology {
    /// Volume (m³).
    #[serde(deserialize_with = "nan_or_f64")]
    pub volume_m3: f64,
    /// Surface area (m²).
    #[serde(deserialize_with = "nan_or_f64")]
    pub area_m2: f64,
    /// Volume-equivalent diameter (6V/pi)^(1/3).
    #[serde(deserialize_with = "nan_or_f64")]
    pub d_eq_m: f64,
    /// Major principal dimension a (m).
    #[serde(deserialize_with = "nan_or_f64")]
    pub a_m: f64,
    /// Intermediate principal dimension b (m).
    #[serde(deserialize_with = "nan_or_f64")]
    pub b_m: f64,
    /// Minor principal dimension c (m).
    #[serde(deserialize_with = "nan_or_f64")]
    pub c_m: f64,
    /// Elongation index EI = b / a.
    #[serde(deserialize_with = "nan_or_f64")]
    pub ei: f64,
    /// Flatness index FI = c / b.
    #[serde(deserialize_with = "nan_or_f64")]
    pub fi: f64,
    /// Wadell sphericity SI = (36 pi V²)^(1/3) / A.
    #[serde(deserialize_with = "nan_or_f64")]
    pub si: f64,
    /// Volume over convex-hull volume (NaN when not computed).
    #[serde(deserialize_with = "nan_or_f64")]
    pub convexity: f64,
    /// 3D box-counting fractal dimension and the R^2 of its log-log fit.
    #[serde(deserialize_with = "nan_or_f64")]
    pub fd: f64,
    /// R² of the log-log fit behind `fd`.
    #[serde(deserialize_with = "nan_or_f64")]
    pub fd_r2: f64,
}

/// Result of crushing one grain.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct CrushOutcome {
    /// Peak force at the catastrophic failure, N.
    #[serde(deserialize_with = "nan_or_f64")]
    pub peak_force_n: f64,
    /// Diameter used for the Jaeger strength (the platen gap at first contact by default, as
    /// in the paper's simulations), m.
    #[serde(deserialize_with = "nan_or_f64")]
    pub d_strength_m: f64,
    /// sigma_f = F_f / d^2, Pa.
    #[serde(deserialize_with = "nan_or_f64")]
    pub sigma_f_pa: f64,
    /// Blocks of the model.
    pub n_blocks: usize,
    /// Bonds of the model.
    pub n_bonds: usize,
    /// Bonds broken at the end.
    pub n_bonds_broken: usize,
    /// Fragments holding more than a few blocks ("primary fragments").
    pub n_primary_fragments: usize,
    /// All fragments.
    pub n_fragments: usize,
    /// The force-displacement curve.
    pub curve: Curve,
    /// Wall time of the crush (s).
    #[serde(deserialize_with = "nan_or_f64")]
    pub wall_seconds: f64,
    /// Quasi-static check: peak kinetic energy over peak strain energy (small = quasi-static).
    #[serde(deserialize_with = "nan_or_f64")]
    pub kinetic_ratio: f64,
}

/// One grain of the study.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct GrainRecord {
    /// Label in the segmentation (or file index for meshes).
    pub label: u32,
    /// Shape and size before breakage.
    pub morphology: Morphology,
    /// Whether the grain touches the scan's border.
    pub touches_border: bool,
    /// Whether the grain passed the selection for crushing.
    pub selected: bool,
    /// The crush result, when the grain was crushed.
    pub crush: Option<CrushOutcome>,
    /// Why crushing failed, if it did (the study goes on).
    pub error: Option<String>,
}

/// One fragment of a crushed grain.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FragmentRecord {
    /// Label of the crushed grain.
    pub parent_label: u32,
    /// Fragment index within that grain.
    pub fragment_id: usize,
    /// Blocks in the fragment.
    pub n_blocks: usize,
    /// Shape and size of the fragment.
    pub morphology: Morphology,
}

/// A regression of y on x (e.g. F_D against d before breakage).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FitRecord {
    /// Which relation: e.g. "fd_vs_d_before", "fd_vs_d_after", "strength_vs_fd", "ei_vs_fd_before".
    pub relation: String,
    /// Name of the x column.
    pub x: String,
    /// Name of the y column.
    pub y: String,
    /// Model name as in grainbreak-stats (linear, exp, exp-loglin, exp-offset, power).
    pub model: String,
    /// Model parameters in the model's order (e.g. [A, B] for A e^(Bx)).
    pub params: Vec<f64>,
    /// Coefficient of determination R².
    #[serde(deserialize_with = "nan_or_f64")]
    pub r2: f64,
    /// Mean squared error of the fit.
    #[serde(deserialize_with = "nan_or_f64")]
    pub mse: f64,
    /// Points fitted.
    pub n: usize,
}

/// Whether one relation differs before and after breakage: Chow's F test of equal
/// parameters of the same model fitted to the grains and to the fragments.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ComparisonRecord {
    /// e.g. "fd_vs_d" (grains before, fragments after).
    pub relation: String,
    /// The model fitted to both.
    pub model: String,
    /// Chow's F statistic.
    #[serde(deserialize_with = "nan_or_f64")]
    pub f_statistic: f64,
    /// Numerator degrees of freedom.
    pub df_num: usize,
    /// Denominator degrees of freedom.
    pub df_den: usize,
    /// P(F >= f_statistic): small means before and after need different curves.
    #[serde(deserialize_with = "nan_or_f64")]
    pub p_value: f64,
    /// Grains in the before fit.
    pub n_before: usize,
    /// Fragments in the after fit.
    pub n_after: usize,
}

/// Weibull statistics of the strengths.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct WeibullSummary {
    /// Which data: "simulation" or "lab".
    pub source: String,
    /// Weibull modulus m.
    #[serde(deserialize_with = "nan_or_f64")]
    pub m: f64,
    /// Characteristic strength sigma_0 (Pa).
    #[serde(deserialize_with = "nan_or_f64")]
    pub sigma0_pa: f64,
    /// 90 % interval of m.
    pub m_ci: [f64; 2],
    /// 90 % interval of sigma_0 (Pa).
    pub sigma0_ci_pa: [f64; 2],
    /// Strengths fitted.
    pub n: usize,
    /// Estimator of m and sigma_0 (e.g. maximum likelihood).
    pub method: String,
    /// Sorted strengths and their survival probabilities (estimator in `estimator`).
    pub strengths_pa: Vec<f64>,
    /// Survival probability of each sorted strength.
    pub survival: Vec<f64>,
    /// The survival-probability estimator.
    pub estimator: String,
}

/// Everything a study produced.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct StudyResults {
    /// Every measured grain.
    pub grains: Vec<GrainRecord>,
    /// Every fragment of every crushed grain.
    pub fragments: Vec<FragmentRecord>,
    /// Weibull fits of the simulated (and lab) strengths.
    pub weibull: Vec<WeibullSummary>,
    /// Regressions of the paper's relations.
    pub fits: Vec<FitRecord>,
    /// Before/after-breakage comparisons of the relations fitted on both.
    #[serde(default)]
    pub comparisons: Vec<ComparisonRecord>,
    /// Lab force–displacement curves, when given.
    pub lab_curves: Vec<Curve>,
    /// Jaeger strengths of the lab tests (from the curves' splitting peaks, or the peak table).
    #[serde(default)]
    pub lab_strengths_pa: Vec<f64>,
    /// Lab files or tests that could not be used, one message each (the others still count).
    #[serde(default)]
    pub lab_issues: Vec<String>,
    /// Input files that could not be used (e.g. open meshes of `input.meshes`).
    #[serde(default)]
    pub input_issues: Vec<String>,
    /// Rate-sweep runs that failed, one message each.
    #[serde(default)]
    pub rate_sweep_errors: Vec<String>,
    /// Optional loading-rate sweep on one grain: (platen velocity m/s, curve).
    pub rate_sweep: Vec<(f64, Curve)>,
    /// Voxel size of the scan, m (z, y, x).
    pub spacing_m: [f64; 3],
    /// Where the voxel size came from: "file", "config", "phantom", or for mesh inputs the
    /// box-counting pitch's origin ("config" or "median-d/40").
    #[serde(default)]
    pub voxel_size_source: String,
    /// One grain's blocks before and after breakage, for the Fig. 10 rendering.
    pub rendering: Option<BreakageRendering>,
    /// Every crushed grain's blocks, compact, for the report's interactive 3D view.
    #[serde(default)]
    pub views: Vec<GrainView>,
    /// A few CT slices with the segmentation's labels, for the segmentation check figure;
    /// `None` when the study had no grey volume (label or mesh input).
    #[serde(default)]
    pub segmentation: Option<SegmentationSlices>,
    /// The calibration stage's outcome and halves, when `[calibrate]` set a target.
    #[serde(default)]
    pub calibration: Option<StudyCalibration>,
}

/// A few z-slices of the grey volume and of its labels, downsampled in-plane, for the
/// segmentation check figure (built by `figures::sample_segmentation_slices`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SegmentationSlices {
    /// Shape of the full volume, voxels (z, y, x).
    pub volume_shape: [usize; 3],
    /// Voxel size of the full volume, m (z, y, x).
    pub spacing_m: [f64; 3],
    /// In-plane downsampling: one slice pixel covers `step` x `step` voxels (1 = none).
    pub step: usize,
    /// Grey values mapped to 0 and 255 (the 1st and 99th percentiles of the chosen slices'
    /// voxels), in the volume's grey units.
    pub grey_window: [f64; 2],
    /// The sampled slices.
    pub slices: Vec<SliceSample>,
}

/// One downsampled z-slice: `height` x `width` pixels, row-major (y, then x).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SliceSample {
    /// z index of the slice in the full volume.
    pub z: usize,
    /// Pixels along y.
    pub height: usize,
    /// Pixels along x.
    pub width: usize,
    /// Windowed grey value of each pixel (the mean of its voxels, mapped through the window).
    pub grey: Vec<u8>,
    /// Label of each pixel (that of its block's centre voxel; 0 = background).
    pub labels: Vec<u32>,
}

/// Compact block geometry of one crushed grain for the report's 3D view (WebGL). Arrays are
/// little-endian and base64-encoded: per block the number of distinct vertices and of faces
/// (u8), per face its loop length (u8) and the loop as block-local vertex indices (u8), the
/// vertices before and after loading (u16 x, y, z: `origin_m + value * step_m`) and the block's
/// fragment (u16, numbered as in fragments.csv). Grain frame, loading along z.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct GrainView {
    /// The grain's label.
    pub label: u32,
    /// Blocks.
    pub n_blocks: usize,
    /// Origin of the quantised vertex coordinates (m).
    pub origin_m: [f64; 3],
    /// Quantisation step (m).
    pub step_m: f64,
    /// Distinct vertices per block (u8, base64).
    pub block_nverts: String,
    /// Faces per block (u8, base64).
    pub block_nfaces: String,
    /// Vertices per face (u8, base64).
    pub loop_lens: String,
    /// Block-local vertex indices of each face (u8, base64).
    pub loops: String,
    /// Vertices before loading (u16 x, y, z, base64).
    pub before: String,
    /// Vertices at the end (u16 x, y, z, base64).
    pub after: String,
    /// Fragment of each block (u16, base64).
    pub fragment: String,
}

/// Block geometry of one crushed grain: every block as a list of planar faces (polygons of
/// (x, y, z) points in metres, grain frame, loading along z) before loading and at the end,
/// and the fragment each block ended in.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct BreakageRendering {
    /// The grain's label.
    pub label: u32,
    /// Faces of each block before loading.
    pub blocks_before: Vec<Vec<Vec<[f64; 3]>>>,
    /// Faces of each block at the end.
    pub blocks_after: Vec<Vec<Vec<[f64; 3]>>>,
    /// Fragment each block ended in.
    pub fragment_of_block: Vec<usize>,
}

/// What the calibration stage did, kept in the study's results.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StudyCalibration {
    /// The calibration rounds and the factor found.
    pub calibration: crate::calibrate::Calibration,
    /// The `calibrate.grains` rule used ("odd", "even" or "all").
    pub rule: String,
    /// Labels of the grains the strengths were calibrated on, by size rank.
    pub calibration_labels: Vec<u32>,
    /// Labels of the other selected grains (the validation half), by size rank.
    pub validation_labels: Vec<u32>,
}

/// The study's morphology record of one measured grain.
pub(crate) fn morph_of(m: &grainbreak_morph::ParticleMeasures) -> Morphology {
    Morphology {
        volume_m3: m.volume_m3,
        area_m2: m.area_m2,
        d_eq_m: m.d_eq_m,
        a_m: m.a_m,
        b_m: m.b_m,
        c_m: m.c_m,
        ei: m.ei,
        fi: m.fi,
        si: m.si,
        convexity: m.convexity,
        fd: m.fd,
        fd_r2: m.fd_r2,
    }
}

/// Writes `v` as pretty JSON, atomically.
pub(crate) fn write_json(
    path: &std::path::Path,
    v: &serde_json::Value,
) -> Result<(), crate::error::StudyError> {
    let s = serde_json::to_string_pretty(v).map_err(crate::error::stage("output"))?;
    grainbreak_volume::atomic::write_atomic_bytes(path, s.as_bytes())
        .map_err(crate::error::stage("output"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_survives_a_json_round_trip() {
        let m = Morphology {
            convexity: f64::NAN,
            d_eq_m: 1e-3,
            ..Default::default()
        };
        let s = serde_json::to_string(&m).unwrap();
        let back: Morphology = serde_json::from_str(&s).unwrap();
        assert!(back.convexity.is_nan());
        assert_eq!(back.d_eq_m, 1e-3);
    }
}
