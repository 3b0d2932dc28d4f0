//! The study configuration (TOML). Every field has a default from the paper, so an empty file
//! is a valid study of the built-in phantom; `grainbreak study --print-config` prints
//! [`DEFAULT_CONFIG_TOML`], the same defaults with a comment on every field.

pub use grainbreak_morph::CountMode;
pub use grainbreak_segment::pipeline::MarkerRule;
use serde::{Deserialize, Serialize};

/// `segment.method`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentMethod {
    /// The classical 3D pipeline (no model weights).
    Watershed,
    /// input.labels as they are.
    Labels,
}
use std::path::PathBuf;

/// Why a study.toml was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not valid TOML, or an unknown key or a wrong type.
    #[error("configuration: {0}")]
    Parse(String),
    /// A field with a value outside its allowed values.
    #[error("configuration field `{field}`: {msg}")]
    Field {
        /// The field, as `section.key`.
        field: String,
        /// What is wrong with its value.
        msg: String,
    },
}

fn field(f: &str, m: impl Into<String>) -> ConfigError {
    ConfigError::Field {
        field: f.into(),
        msg: m.into(),
    }
}

/// A study, as `study.toml` describes it: one section per stage.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StudyConfig {
    /// `[input]`.
    pub input: InputConfig,
    /// `[segment]`.
    pub segment: SegmentConfig,
    /// `[select]`.
    pub select: SelectConfig,
    /// `[measure]`.
    pub measure: MeasureConfig,
    /// `[fractal]`.
    pub fractal: FractalConfig,
    /// Crusher parameters: Table 1 of the paper by default (see `grainbreak crush`).
    pub crush: grainbreak_dem::Params,
    /// `[strength]`.
    pub strength: StrengthConfig,
    /// `[lab]`.
    pub lab: LabConfig,
    /// `[rate_sweep]`.
    pub rate_sweep: RateSweepConfig,
    /// `[paraview]`.
    pub paraview: ParaviewConfig,
    /// `[calibrate]`.
    pub calibrate: CalibrateConfig,
}

/// Optional calibration of the bond strengths before the crush stage, on part of the
/// selected grains, the rest validating it (`calibrate_stage`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrateConfig {
    /// Target Weibull sigma_0 ("51.38MPa"); unset = no calibration, `[crush]` as given.
    pub target_sigma0: Option<String>,
    /// Which selected grains calibrate, by rank of size (smallest first): "odd" (ranks
    /// 1, 3, 5, ...; the even ranks validate), "even", or "all" (no validation half).
    pub grains: String,
    /// Stop when sigma_0 is within this relative tolerance of the target.
    pub tolerance: f64,
    /// At most this many rounds (each crushes every calibration grain).
    pub max_rounds: usize,
}

impl Default for CalibrateConfig {
    fn default() -> Self {
        CalibrateConfig {
            target_sigma0: None,
            grains: "odd".into(),
            tolerance: 0.02,
            max_rounds: 6,
        }
    }
}

/// `[input]`: what the study starts from.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct InputConfig {
    /// Grey CT volume (TIFF, slice folder, NRRD, NIfTI, raw). Empty = the built-in phantom.
    pub volume: Option<PathBuf>,
    /// A label volume to use instead of segmenting (segment.method = "labels").
    pub labels: Option<PathBuf>,
    /// A folder of closed grain meshes (STL/PLY/OBJ) instead of a volume.
    pub meshes: Option<PathBuf>,
    /// Length of one mesh coordinate unit ("1mm", "1um", "1m"; STL files carry no unit).
    pub mesh_unit: String,
    /// Rescale every mesh grain to this volume-equivalent diameter ("1.5mm"); none = as read.
    pub mesh_scale_to_d: Option<String>,
    /// Map the folder's volume-equivalent diameters onto this range (["1.2mm", "1.8mm"]),
    /// smallest to the lower end, largest to the upper, keeping the relative sizes
    /// (`mesh_input::range_scale_factors`); exclusive with `mesh_scale_to_d`.
    pub mesh_scale_to_range: Option<[String; 2]>,
    /// Voxel size overriding the file's ("20um", "0.02mm", metres).
    pub voxel_size: Option<String>,
    /// Raw files only.
    pub raw_shape: Option<String>,
    /// Raw files only: element type (u8, u16, u32, f32).
    pub raw_dtype: Option<String>,
    /// Raw files only: byte order (little, big).
    pub raw_endian: String,
    /// Built-in phantom used when no input is given.
    pub phantom_shape: String,
    /// Grains of the built-in phantom.
    pub phantom_grains: usize,
    /// Voxel size of the built-in phantom ("20um").
    pub phantom_voxel_size: String,
    /// Seed of the built-in phantom.
    pub phantom_seed: u64,
}

impl InputConfig {
    /// The sizing of mesh grains these fields ask for, checked.
    pub fn mesh_scale(&self) -> Result<MeshScale, ConfigError> {
        let len = |name: &'static str, s: &str| {
            grainbreak_volume::units::parse_length_m(s).map_err(|e| field(name, e.to_string()))
        };
        match (&self.mesh_scale_to_d, &self.mesh_scale_to_range) {
            (Some(_), Some(_)) => Err(field(
                "input.mesh_scale_to_range",
                "give mesh_scale_to_d or mesh_scale_to_range, not both",
            )),
            (Some(d), None) => Ok(MeshScale::ToD(len("input.mesh_scale_to_d", d)?)),
            (None, Some([lo, hi])) => {
                let (lo, hi) = (
                    len("input.mesh_scale_to_range", lo)?,
                    len("input.mesh_scale_to_range", hi)?,
                );
                MeshScale::range(lo, hi).map_err(|e| field("input.mesh_scale_to_range", e))
            }
            (None, None) => Ok(MeshScale::AsRead),
        }
    }
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            volume: None,
            labels: None,
            meshes: None,
            mesh_unit: "1mm".into(),
            mesh_scale_to_d: None,
            mesh_scale_to_range: None,
            voxel_size: None,
            raw_shape: None,
            raw_dtype: None,
            raw_endian: "little".into(),
            phantom_shape: "96x256x256".into(),
            phantom_grains: 100,
            phantom_voxel_size: "20um".into(),
            phantom_seed: 1,
        }
    }
}

/// `[segment]`: the classical segmentation, or labels as given.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentConfig {
    /// "watershed" (default), or "labels" to use input.labels as they are.
    pub method: SegmentMethod,
    /// Median filter edge in voxels (0 or 1 = none).
    pub median: usize,
    /// "surface" (the default of `grainbreak segment`), "otsu" or a number (manual threshold
    /// in grey units).
    pub threshold: String,
    /// "peak-local-max" (scikit-image's rule, the default) or "h-maxima" (spam's), as
    /// `grainbreak segment --markers`.
    pub markers: MarkerRule,
    /// h of the h-maxima, voxels.
    pub h: f64,
    /// min_distance of peak-local-max, voxels.
    pub min_distance: usize,
    /// The saddle merge: "auto" (ratio chosen from the volume, the default), "off", or a
    /// ratio in (0, 1], as `grainbreak segment --merge-saddle`.
    pub merge_saddle: String,
    /// spam's over-segmentation merge threshold (`--merge-over`); absent = off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub merge_over: Option<f64>,
    /// Drop grains smaller than this many voxels.
    pub min_grain_voxels: u64,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        SegmentConfig {
            method: SegmentMethod::Watershed,
            median: 3,
            threshold: "surface".into(),
            markers: MarkerRule::PeakLocalMax,
            h: 1.0,
            min_distance: grainbreak_segment::pipeline::DEFAULT_MIN_DISTANCE,
            merge_saddle: "auto".into(),
            merge_over: None,
            min_grain_voxels: 27,
        }
    }
}

/// `[select]`: which grains are crushed.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SelectConfig {
    /// Volume-equivalent diameter range of grains to crush, mm (paper: 1.2-2.0 mm). Use
    /// "scaled" to take the phantom's scaled range.
    pub d_min_mm: f64,
    /// Upper end of the diameter range, mm.
    pub d_max_mm: f64,
    /// Only crush grains not cut by the volume border.
    pub drop_border: bool,
    /// At most this many grains are crushed (0 = all selected), taken in label order.
    pub max_grains: usize,
}

impl Default for SelectConfig {
    fn default() -> Self {
        SelectConfig {
            d_min_mm: 1.2,
            d_max_mm: 2.0,
            drop_border: true,
            max_grains: 0,
        }
    }
}

/// `[measure]`: meshing and shape measures.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MeasureConfig {
    /// Gaussian pre-smoothing before marching cubes, voxels (spam: 0.75; 0 = none).
    pub smooth_sigma_vox: f64,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        MeasureConfig {
            smooth_sigma_vox: 0.75,
        }
    }
}

/// `[fractal]`: the box counting of grains and fragments.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FractalConfig {
    /// "mass" (paper), "boundary" or "outline", as `grainbreak fractal --mode`.
    pub mode: CountMode,
    /// Fragments and grains are voxelised at this pitch, as a fraction of the scan voxel size
    /// (1 = same resolution as the scan).
    pub pitch_ratio: f64,
    /// Size-normalised counting: each grain and fragment is voxelised on its own grid with
    /// this many voxels across its largest extent (`grainbreak fractal --normalise`), so that
    /// F_D reads shape, not size in voxels (at one pitch mass counting rises with the object's
    /// size, ../shared/design/analysis.md). Unset: one pitch for everything (`pitch_ratio`).
    /// Left out of the serialised config when unset, so studies without it keep their resume
    /// fingerprints.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub normalise_vox: Option<usize>,
}

impl Default for FractalConfig {
    fn default() -> Self {
        FractalConfig {
            mode: CountMode::Mass,
            pitch_ratio: 1.0,
            normalise_vox: None,
        }
    }
}

/// `[strength]`: the strength definition and the Weibull fit.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct StrengthConfig {
    /// Diameter in sigma_f = F_f / d^2: "platen-gap" (the gap at first contact, as the
    /// paper's simulations) or "d-eq" (volume-equivalent diameter).
    pub diameter: String,
    /// Weibull fit: "mle" or "lsq".
    pub weibull_method: String,
    /// Survival estimator: "paper", "mean-rank", "hazen" or "bernard".
    pub estimator: String,
    /// Confidence level of the intervals.
    pub confidence: f64,
}

impl Default for StrengthConfig {
    fn default() -> Self {
        StrengthConfig {
            diameter: "platen-gap".into(),
            weibull_method: "mle".into(),
            estimator: "paper".into(),
            confidence: 0.95,
        }
    }
}

/// `[lab]`: optional lab tests to compare with.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LabConfig {
    /// Optional table of lab tests with diameter and peak force columns (d_mm, force_n) and
    /// optionally a test id (test_id). With `curves`, it gives each curve's diameter (by test
    /// id) and the strengths come from the curves' detected splitting peaks instead.
    pub peaks: Option<PathBuf>,
    /// Optional lab force-displacement curves: a folder of CSVs (one test per file, or long
    /// format with a test id column) or one such file.
    pub curves: Option<PathBuf>,
    /// Splitting-peak rule for the curves: a "major drop" falls by at least this fraction of
    /// the running maximum force; the splitting peak is the peak before the last major drop.
    pub peak_drop_fraction: f64,
}

impl Default for LabConfig {
    fn default() -> Self {
        LabConfig {
            peaks: None,
            curves: None,
            peak_drop_fraction: grainbreak_stats::PeakRule::default().drop_fraction,
        }
    }
}

/// `[rate_sweep]`: optional loading-rate sweep on one grain (Fig. 5).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RateSweepConfig {
    /// Platen velocities, m/s (each platen), at which one grain is crushed again to show the
    /// dynamic effect (paper Fig. 5 swept 0.01-0.5 m/s). Empty = no sweep.
    pub velocities_m_s: Vec<f64>,
    /// The grain swept: a label, or 0 for the smallest selected grain (the cheapest to crush).
    pub label: u32,
}

/// ParaView time series (VTK XML, `grains/label_NNNNN/crush/crush.pvd`) for chosen grains.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ParaviewConfig {
    /// Labels of the grains whose crush is written frame by frame (empty = none; the
    /// before/after files are written for every grain).
    pub labels: Vec<u32>,
    /// A frame every this many steps (1..=10^9), plus the last step.
    pub every_steps: u64,
}

impl Default for ParaviewConfig {
    fn default() -> Self {
        ParaviewConfig {
            labels: Vec::new(),
            every_steps: 1000,
        }
    }
}

impl StudyConfig {
    /// Parses and checks a study.toml.
    pub fn from_toml(text: &str) -> Result<StudyConfig, ConfigError> {
        let c: StudyConfig = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Check values that the types cannot, naming the field and the allowed values.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let one_of = |f: &str, v: &str, allowed: &[&str]| {
            if allowed.contains(&v) {
                Ok(())
            } else {
                Err(field(
                    f,
                    format!("`{v}` is not one of {}", allowed.join(", ")),
                ))
            }
        };
        if !matches!(self.segment.threshold.as_str(), "surface" | "otsu")
            && self.segment.threshold.parse::<f64>().is_err()
        {
            return Err(field(
                "segment.threshold",
                format!(
                    "`{}` is not `surface`, `otsu` or a number",
                    self.segment.threshold
                ),
            ));
        }
        if !(self.segment.h > 0.0 && self.segment.h.is_finite()) {
            return Err(field("segment.h", "must be positive"));
        }
        if self.segment.min_distance == 0 {
            return Err(field("segment.min_distance", "must be at least 1 voxel"));
        }
        grainbreak_segment::pipeline::SaddleMerge::parse(&self.segment.merge_saddle)
            .map_err(|e| field("segment.merge_saddle", e))?;
        if let Some(t) = self.segment.merge_over {
            if !(t > 0.0 && t.is_finite()) {
                return Err(field("segment.merge_over", "must be positive"));
            }
        }
        if self.segment.method == SegmentMethod::Labels && self.input.labels.is_none() {
            return Err(field(
                "input.labels",
                "segment.method = \"labels\" needs input.labels",
            ));
        }
        if !(self.select.d_min_mm >= 0.0 && self.select.d_max_mm > self.select.d_min_mm) {
            return Err(field(
                "select.d_max_mm",
                "the size range must have 0 <= d_min_mm < d_max_mm",
            ));
        }
        if !(0.0..=5.0).contains(&self.measure.smooth_sigma_vox) {
            return Err(field(
                "measure.smooth_sigma_vox",
                "must be in [0, 5] voxels",
            ));
        }
        if !(self.fractal.pitch_ratio > 0.05 && self.fractal.pitch_ratio <= 4.0) {
            return Err(field("fractal.pitch_ratio", "must be in (0.05, 4]"));
        }
        if let Some(n) = self.fractal.normalise_vox {
            if !(8..=512).contains(&n) {
                return Err(field(
                    "fractal.normalise_vox",
                    "must be 8 to 512 voxels across",
                ));
            }
        }
        one_of(
            "strength.diameter",
            &self.strength.diameter,
            &["platen-gap", "d-eq"],
        )?;
        one_of(
            "strength.weibull_method",
            &self.strength.weibull_method,
            &["mle", "lsq"],
        )?;
        one_of(
            "strength.estimator",
            &self.strength.estimator,
            &["paper", "mean-rank", "hazen", "bernard"],
        )?;
        if !(self.strength.confidence > 0.0 && self.strength.confidence < 1.0) {
            return Err(field("strength.confidence", "must be in (0, 1)"));
        }
        if !(self.lab.peak_drop_fraction > 0.0 && self.lab.peak_drop_fraction < 1.0) {
            return Err(field("lab.peak_drop_fraction", "must be in (0, 1)"));
        }
        for &v in &self.rate_sweep.velocities_m_s {
            // The crusher's own range (Params::validate): below 1 mm/s a crush takes hours.
            if !(1e-3..=10.0).contains(&v) {
                return Err(field(
                    "rate_sweep.velocities_m_s",
                    format!("{v} is not a platen velocity in [0.001, 10] m/s"),
                ));
            }
        }
        if !(1..=1_000_000_000).contains(&self.paraview.every_steps) {
            return Err(field(
                "paraview.every_steps",
                format!("{} is outside 1..=1000000000", self.paraview.every_steps),
            ));
        }
        if self.rate_sweep.velocities_m_s.len() > 12 {
            return Err(field(
                "rate_sweep.velocities_m_s",
                "at most 12 velocities (each is a full crush)",
            ));
        }
        self.crush
            .validate()
            .map_err(|e| field("crush", e.to_string()))?;
        grainbreak_volume::units::parse_length_m(&self.input.mesh_unit)
            .map_err(|e| field("input.mesh_unit", e.to_string()))?;
        self.input.mesh_scale()?;
        one_of(
            "calibrate.grains",
            &self.calibrate.grains,
            &["odd", "even", "all"],
        )?;
        if let Some(t) = &self.calibrate.target_sigma0 {
            let pa = grainbreak_volume::units::parse_stress_pa(t)
                .map_err(|e| field("calibrate.target_sigma0", e.to_string()))?;
            let opts = crate::calibrate::CalibrateOptions {
                target_sigma0_pa: pa,
                tolerance: self.calibrate.tolerance,
                max_rounds: self.calibrate.max_rounds,
                platen_gap: self.strength.diameter == "platen-gap",
            };
            opts.validate(2, &self.crush)
                .map_err(|e| field("calibrate", e.to_string()))?;
        }
        let inputs = [&self.input.volume, &self.input.meshes]
            .iter()
            .filter(|p| p.is_some())
            .count();
        if inputs > 1 {
            return Err(field(
                "input",
                "give input.volume or input.meshes, not both",
            ));
        }
        Ok(())
    }
}

/// The default configuration with every field explained (what `--print-config` prints).
pub fn default_config_toml() -> String {
    let crush = grainbreak_dem::Params::default().to_toml();
    let crush: String = crush
        .lines()
        .map(|l| {
            let key = l.split('=').next().unwrap_or("").trim();
            match crush_comment(key) {
                Some(c) => format!("# {c}\n{l}\n"),
                None => format!("{l}\n"),
            }
        })
        .collect();
    format!("{DEFAULT_CONFIG_TOML}\n# Crusher (bonded-block DEM). Defaults: Table 1 of the paper; SI units.\n[crush]\n{}", strip_tables(&crush))
}

fn strip_tables(s: &str) -> String {
    // `to_toml` of the crusher puts nested tables (e.g. [cut]) after the plain keys; prefix them.
    s.lines()
        .map(|l| {
            if l.starts_with('[') && !l.starts_with("[crush") {
                format!("[crush.{}\n", &l[1..])
            } else {
                format!("{l}\n")
            }
        })
        .collect()
}

fn crush_comment(key: &str) -> Option<&'static str> {
    Some(match key {
        "n_blocks" => "Number of Voronoi blocks N_c (paper: 500)",
        "seed" => "Seed of the block seeds",
        "lloyd_iterations" => "Lloyd iterations spreading the seeds",
        "min_bond_area_ratio" => "Faces below this fraction of the mean bond area are not bonded",
        "density_kg_m3" => "Particle density, kg/m^3 (Table 1: 2650)",
        "local_damping" => "Local damping (Table 1: 0.5)",
        "friction" => "Friction coefficient (Table 1: 0.5)",
        "bond_modulus_pa" => "Bond effective modulus, Pa (Table 1: 1.9 GPa)",
        "bond_stiffness_ratio" => "Bond normal to shear stiffness ratio (Table 1: 2.5)",
        "bond_tensile_strength_pa" => "Bond tensile strength, Pa (Table 1: 29 MPa)",
        "bond_cohesion_pa" => "Bond cohesive strength, Pa (Table 1: 28.5 MPa)",
        "bond_friction_angle_deg" => "Bond friction angle, degrees (PFC default 0)",
        "moment_factor" => "Moment contribution factor beta (PFC default 1)",
        "bond_radius_multiplier" => "Bond radius multiplier lambda, pfc section only",
        "bond_section" => "Bond cross-section: \"face\" (shared face) or \"pfc\" (enclosing disc)",
        "block_modulus_pa" => "Rblock effective modulus, Pa (Table 1: 1.9 GPa)",
        "block_stiffness_ratio" => "Rblock normal to shear stiffness ratio (Table 1: 2.5)",
        "wall_modulus_pa" => "Wall elastic modulus, Pa (Table 1: 1.9 GPa)",
        "wall_stiffness_ratio" => "Wall normal to shear stiffness ratio (Table 1: 1)",
        "platen_velocity_m_s" => {
            "Speed of each platen, m/s (paper: 0.04; they close at twice this)"
        }
        "ramp_time_s" => "Smooth velocity ramp from rest, s",
        "timestep_safety" => "Safety factor on the critical time step",
        "gravity_m_s2" => "Gravity along -z, m/s^2 (off)",
        "drop_fraction" => {
            "Failure: force below this fraction of the peak after the peak, with two primary pieces"
        }
        "split_largest_ratio" => {
            "Failure: largest bonded piece below this fraction of the grain after the peak (0 = off)"
        }
        "post_drop_closure_ratio" => {
            "Extra closure after failure (fraction of the gap) so fragments separate"
        }
        "max_closure_ratio" => "Stop at this closure (fraction of the initial gap)",
        "max_steps" => "Hard limit on steps",
        "record_every" => "Force-displacement row every N steps",
        "vtk_every" => "ParaView frame every N steps (0 = before and after only)",
        "primary_fragment_ratio" => "Primary fragment: at least this fraction of the grain volume",
        "loose_bond_ratio" => "Loose fragment count ignores bonds below this load fraction",
        "contact_margin_ratio" => "Contact search margin, fraction of the mean block radius",
        _ => return None,
    })
}

/// The documented defaults of every section but `[crush]` (appended by [`default_config_toml`]).
pub const DEFAULT_CONFIG_TOML: &str = r#"# grainbreak study configuration. Every field is optional; these are the defaults.
# Units: SI unless a name says otherwise (_mm, _vox).

[input]
# Grey CT volume (TIFF stack, slice folder, NRRD, NIfTI, raw). Leave out for the built-in phantom.
# volume = "scan.tif"
# A label volume to use instead of segmenting (with segment.method = "labels").
# labels = "labels.tif"
# A folder of closed grain meshes (STL/PLY/OBJ) to crush directly, instead of a volume.
# meshes = "grains/"
# Length of one mesh coordinate unit (STL has none): "1mm", "1um", "1m".
mesh_unit = "1mm"
# Rescale every mesh grain to this volume-equivalent diameter (e.g. "1.5mm"); unset = as read.
# mesh_scale_to_d = "1.5mm"
# Or map the folder's sizes onto a range, smallest to the lower end, largest to the upper,
# keeping the relative sizes (log-affine); the paper's grains are 1.2-1.8 mm.
# mesh_scale_to_range = ["1.2mm", "1.8mm"]
# Box counting of mesh grains uses voxel_size as the pitch when given, else 1/40 of the
# median grain diameter.
# Voxel size overriding the file's: metres, or with a unit ("20um", "0.02mm").
# voxel_size = "20um"
# Raw files only: shape ZxYxX and element type u8|u16|u32|f32.
# raw_shape = "90x1400x1400"
# raw_dtype = "u16"
raw_endian = "little"
# The built-in phantom (used when no volume, labels or meshes are given).
phantom_shape = "96x256x256"
phantom_grains = 100
phantom_voxel_size = "20um"
phantom_seed = 1

[segment]
# "watershed": the classical 3D pipeline (no model weights); "labels": use input.labels.
method = "watershed"
# Median filter edge, voxels (0 = none).
median = 3
# "surface" (the grey value at the grains' surface, grainbreak segment's default), "otsu",
# or a manual threshold in grey units.
threshold = "surface"
# Watershed seeds: "peak-local-max" (scikit-image's rule) or "h-maxima" of the distance
# map (spam's).
markers = "peak-local-max"
# h of the h-maxima, voxels.
h = 1.0
# min_distance of peak-local-max, voxels (2 over-seeds; the saddle merge joins the pieces).
min_distance = 2
# Saddle merge of the watershed pieces: "auto" (ratio from the volume's saddle ratios),
# "off", or a ratio in (0, 1].
merge_saddle = "auto"
# spam's over-segmentation merge (its chain: markers = "h-maxima", merge_saddle = "off",
# merge_over = 0.7); absent = off.
# merge_over = 0.7
# Grains smaller than this many voxels are dropped.
min_grain_voxels = 27

[select]
# Grains crushed: volume-equivalent diameter range, mm (paper: 1.2-2.0 mm). The phantom's
# grains are scaled to fit its box; the study then uses the phantom's scaled range.
d_min_mm = 1.2
d_max_mm = 2.0
# Skip grains cut by the volume border (their shape is incomplete).
drop_border = true
# Crush at most this many grains (0 = all selected), in label order.
max_grains = 0

[measure]
# Gaussian pre-smoothing of each grain before marching cubes, voxels (spam 0.75; 0 = none).
smooth_sigma_vox = 0.75

[fractal]
# Box counting: "mass" (the paper's count of boxes holding the object), "boundary", "outline".
mode = "mass"
# Voxelisation pitch of grains and fragments, as a fraction of the scan voxel size.
pitch_ratio = 1.0
# Size-normalised F_D instead: every grain and fragment on its own grid, this many voxels
# across its largest extent (8-512; unset = one pitch for all, which makes F_D grow with size).
# normalise_vox = 64

[strength]
# d in sigma_f = F_f / d^2: "platen-gap" (gap at first contact, the paper's simulations) or "d-eq".
diameter = "platen-gap"
# Weibull fit: "mle" (maximum likelihood) or "lsq" (least squares on the Weibull plot).
weibull_method = "mle"
# Survival probability estimator: "paper" (Eq. 3), "mean-rank", "hazen", "bernard".
estimator = "paper"
# Confidence level of the intervals on m and sigma_0.
confidence = 0.95

[lab]
# Lab single-particle tests, to compare with the simulation (optional).
# peaks = "lab_peaks.csv"    # columns d_mm, force_n
# curves = "lab_curves/"     # force-displacement CSVs (one test per file, or long format)
# With both, each curve's diameter comes from peaks (matched by test_id) and the lab
# strengths use the curves' detected catastrophic splitting peaks.
# Splitting peak: the peak before the last drop of at least this fraction of the running
# maximum force (asperity drops are smaller).
peak_drop_fraction = 0.5

[rate_sweep]
# Crush one grain again at these platen velocities, m/s (paper Fig. 5: 0.01-0.5 m/s).
# Empty = no sweep. Each velocity is a full crush: slow velocities take long.
velocities_m_s = []
# The grain swept: a label, or 0 for the smallest selected grain.
label = 0

[paraview]
# Grains whose crush is also written as a ParaView time series (grains/label_NNNNN/crush/crush.pvd:
# blocks with fragment ids, bonds with state and stresses, platens), e.g. labels = [3, 17].
labels = []
# A frame every this many time steps, and the last step.
every_steps = 1000

[calibrate]
# Scale the bond strengths (tensile strength and cohesion, their ratio kept) until the
# Weibull sigma_0 of the calibration grains matches this target, then crush every selected
# grain with the calibrated strengths (the paper calibrated to its lab: 50.65 MPa measured,
# 51.38 MPa simulated). Unset = the [crush] strengths as given. E.g. target_sigma0 = "51.38MPa"
# Which selected grains calibrate, by rank of size (smallest first): "odd" (ranks 1, 3, 5, ...;
# the even ranks validate: both halves span the same sizes), "even", or "all" (no validation).
grains = "odd"
# Stop when sigma_0 is within this relative tolerance of the target.
tolerance = 0.02
# At most this many rounds; each crushes every calibration grain.
max_rounds = 6
"#;

/// How the grains of a mesh folder are sized before they are measured and crushed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MeshScale {
    /// The file's coordinates times the mesh unit.
    AsRead,
    /// Every grain rescaled to this volume-equivalent diameter, m (for
    /// meshes in arbitrary units, like `grainbreak crush --scale-to-d`).
    ToD(f64),
    /// The folder's diameters mapped onto [lo, hi], m, by [`crate::mesh_input::range_scale_factors`]: the
    /// smallest grain becomes lo, the largest hi, and the order and the ratios of the sizes
    /// in between are kept (up to one common power).
    ToRange(f64, f64),
}

impl MeshScale {
    /// [`MeshScale::ToRange`] after checking 0 < lo <= hi (both finite).
    pub fn range(lo: f64, hi: f64) -> Result<MeshScale, String> {
        if lo > 0.0 && hi >= lo && hi.is_finite() {
            Ok(MeshScale::ToRange(lo, hi))
        } else {
            Err(format!("[{lo} m, {hi} m]: need 0 < lower <= upper"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_default_parses_to_the_default() {
        let j = |c: &StudyConfig| serde_json::to_value(c).unwrap();
        let c = StudyConfig::from_toml(&default_config_toml()).unwrap();
        assert_eq!(j(&c), j(&StudyConfig::default()));
        assert_eq!(
            j(&StudyConfig::from_toml("").unwrap()),
            j(&StudyConfig::default())
        );
    }

    #[test]
    fn errors_name_the_field_and_allowed_values() {
        let e = StudyConfig::from_toml("[strength]\nestimator = \"median\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("strength.estimator") && e.contains("hazen"),
            "{e}"
        );
        let e = StudyConfig::from_toml("[select]\nd_min_mm = 3.0\nd_max_mm = 2.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("select.d_max_mm"), "{e}");
        let e = StudyConfig::from_toml("[segment]\ncolour = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("colour"), "{e}");
        let e = StudyConfig::from_toml("[crush]\nn_blocks = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("crush"), "{e}");
        // Typed options: serde names the value, the allowed ones and the line.
        let e = StudyConfig::from_toml("[segment]\nmarkers = \"peak\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("markers") && e.contains("peak-local-max") && e.contains("h-maxima"),
            "{e}"
        );
        let e = StudyConfig::from_toml("[fractal]\nmode = \"volume\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mode") && e.contains("boundary"), "{e}");
        let e = StudyConfig::from_toml("[segment]\nthreshold = \"high\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("segment.threshold"), "{e}");
        let e = StudyConfig::from_toml("[fractal]\nnormalise_vox = 4\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("fractal.normalise_vox"), "{e}");
        let c = StudyConfig::from_toml("[fractal]\nnormalise_vox = 64\n").unwrap();
        assert_eq!(c.fractal.normalise_vox, Some(64));
        for bad in ["\"sometimes\"", "\"1.5\"", "\"0\""] {
            let e = StudyConfig::from_toml(&format!("[segment]\nmerge_saddle = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("segment.merge_saddle") && e.contains("auto"),
                "{e}"
            );
        }
        let e = StudyConfig::from_toml("[segment]\nmerge_over = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("segment.merge_over"), "{e}");
        // spam's chain, the default until 2026-12-25, is still one config away.
        let c = StudyConfig::from_toml(
            "[segment]\nmarkers = \"h-maxima\"\nmerge_saddle = \"off\"\nmerge_over = 0.7\n",
        )
        .unwrap();
        let p = crate::reconstruct::segment_params(&c).unwrap();
        use grainbreak_segment::pipeline::{Markers, SaddleMerge};
        assert_eq!(p.markers, Markers::HMaxima { h: 1.0 });
        assert_eq!((p.merge_saddle, p.merge_over), (None, Some(0.7)));
        let p = crate::reconstruct::segment_params(&StudyConfig::default()).unwrap();
        assert_eq!(p.merge_saddle, Some(SaddleMerge::Auto));
        let c = StudyConfig::from_toml("[segment]\nmerge_saddle = \"0.9\"\n").unwrap();
        let p = crate::reconstruct::segment_params(&c).unwrap();
        assert_eq!(p.merge_saddle, Some(SaddleMerge::Ratio(0.9)));
    }

    /// An unset `normalise_vox` leaves the serialised `[fractal]` as it was, so the resume
    /// fingerprints of existing studies (which hash it) do not change.
    #[test]
    fn unset_normalise_keeps_the_fractal_fingerprint_text() {
        let f = FractalConfig::default();
        assert_eq!(
            serde_json::to_string(&f).unwrap(),
            r#"{"mode":"mass","pitch_ratio":1.0}"#
        );
    }

    #[test]
    fn one_spelling_per_option_in_cli_and_study_toml() {
        // study.toml and the command line read the same names (and the old CLI spellings).
        for (text, want) in [
            ("h-maxima", MarkerRule::HMaxima),
            ("peak-local-max", MarkerRule::PeakLocalMax),
            ("hmaxima", MarkerRule::HMaxima),
            ("peaks", MarkerRule::PeakLocalMax),
        ] {
            let c = StudyConfig::from_toml(&format!("[segment]\nmarkers = \"{text}\"\n")).unwrap();
            assert_eq!(c.segment.markers, want);
        }
        // Written back in the canonical spelling.
        let c = StudyConfig::from_toml("[segment]\nmarkers = \"peaks\"\n").unwrap();
        let j = serde_json::to_value(&c).unwrap();
        assert_eq!(j["segment"]["markers"], "peak-local-max");
        assert_eq!(j["fractal"]["mode"], "mass");
        assert_eq!(j["segment"]["method"], "watershed");
    }
}
