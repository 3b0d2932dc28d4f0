//! The parameters of the classical pipeline ([`super::segment`]) and the summary it returns.

use crate::grid::Connectivity;
use crate::smooth::Sigma;

/// Denoising step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Denoise {
    /// No filtering.
    None,
    /// Median over a cube of this odd edge (3 = the usual 3^3).
    Median(usize),
    /// Separable Gaussian.
    Gaussian(Sigma),
    /// Edge-preserving bilateral filter (spatial sigma in voxels, range sigma in grey units
    /// of the data the filter sees, i.e. 0..1 after normalisation).
    Bilateral {
        /// Spatial sigma, voxels.
        sigma_spatial: f64,
        /// Range sigma, grey units of the normalised data.
        sigma_range: f64,
    },
}

/// How the solid is separated from the pore.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Threshold {
    /// The default: the grey value at the grains' surface
    /// ([`crate::threshold::threshold_surface`]): a fraction of the way from the pore's to the
    /// solid's interior grey level, computed from the blur and the grain size the histogram
    /// shows (`None`) or given (`Some(level)`, in (0, 1); 0.5 is the midpoint of the phases).
    Surface(Option<f64>),
    /// Otsu's threshold; solid = brighter class.
    Otsu,
    /// Threshold at this fraction of the way from the mean of Otsu's pore class to the mean of
    /// its solid class (`threshold::threshold_otsu_level`; 0.5 is Otsu again, up to a grey
    /// level). Lower values count more of the partial-volume rim of the grains as solid (with
    /// `dark_solid` too: the level is always measured from the pore side).
    OtsuLevel(f64),
    /// Multi-level Otsu with `classes` classes; solid = classes `solid_from..` (0-based, so
    /// with 3 classes `solid_from = 2` keeps only the brightest phase, 1 the two brightest).
    MultiOtsu {
        /// Classes of the histogram.
        classes: usize,
        /// First class counted as solid (0-based).
        solid_from: usize,
    },
    /// Fixed threshold in the grey units the step sees (after normalisation, if any).
    Manual(f64),
}

/// How watershed seeds are found on the distance map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Markers {
    /// spam: h-maxima of the EDT, `h` in voxels of the finest spacing (1 = spam's default).
    HMaxima {
        /// Dynamic a maximum needs to be a marker, voxels of the finest spacing.
        h: f64,
    },
    /// scikit-image: `peak_local_max(edt, min_distance)`.
    PeakLocalMax {
        /// Peaks closer than this (voxels, Chebyshev) to a higher one are dropped.
        min_distance: usize,
        /// Drop peaks within `min_distance` of the volume's border (scikit-image's default).
        exclude_border: bool,
    },
}

/// The marker rule by name, as the command line, study.toml and Python spell it (kebab-case;
/// the older command-line spellings `hmaxima` and `peaks` are still read).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum MarkerRule {
    /// [`Markers::HMaxima`].
    #[serde(alias = "hmaxima")]
    #[cfg_attr(feature = "clap", value(alias = "hmaxima"))]
    HMaxima,
    /// [`Markers::PeakLocalMax`].
    #[serde(alias = "peaks")]
    #[cfg_attr(feature = "clap", value(alias = "peaks"))]
    PeakLocalMax,
}

impl MarkerRule {
    /// The rule with its parameter: `h` for h-maxima, `min_distance` and `exclude_border`
    /// for peak_local_max.
    pub fn with(self, h: f64, min_distance: usize, exclude_border: bool) -> Markers {
        match self {
            MarkerRule::HMaxima => Markers::HMaxima { h },
            MarkerRule::PeakLocalMax => Markers::PeakLocalMax {
                min_distance,
                exclude_border,
            },
        }
    }
}

/// spam's over-segmentation merge threshold, the partner of h-maxima markers
/// (`--markers h-maxima --merge-over 0.7`, grainbreak's default until 2026-12-25).
///
/// h-maxima with h = 1 voxel (spam's default) puts two seeds in a grain whose distance map has
/// two maxima of dynamic >= 1 voxel — common in elongated and angular grains — so the bare
/// watershed over-splits (368 grains for 300 on the 90 x 700 x 700 dense phantom, 57 grains
/// split). The two halves of a split grain share a contact nearly as wide as the grain, so
/// spam's coefficient `A_max r_eq / V` is large (1.19 for a sphere cut through its centre),
/// whereas two real grains pressed together share a contact disc of radius `a` with
/// coefficient about `3 a^2 / (4 r^2)`: 0.7 needs `a` of about 0.97 `r`. It stopped being the
/// default because packings whose grains meet along whole flat facets (the gen2 matrix of
/// bench/segment/README-matrix.md) are exactly such contacts, and h = 1 seeds too few of them.
pub const DEFAULT_MERGE_OVER: f64 = 0.7;

/// `min_distance` of the default markers: peak_local_max at the finest spacing that still
/// keeps two peaks of one plateau apart. The default over-seeds on purpose and lets the saddle
/// merge ([`SaddleMerge::Auto`]) decide which pieces are one grain, so no grain-size scale is
/// built in (scikit-image's tuned `min_distance` is 2-3 on grains 10-40 voxels across and
/// 10-12 on grainbreak's 44-voxel phantom; one fixed value cannot serve both).
pub const DEFAULT_MIN_DISTANCE: usize = 2;

/// The ratio of the saddle merge ([`crate::saddle`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SaddleMerge {
    /// Chosen from the volume's saddle ratios ([`crate::saddle::choose_saddle_ratio`]).
    Auto,
    /// This ratio, in (0, 1].
    Ratio(f64),
}

impl SaddleMerge {
    /// Reads `auto`, `off` (no saddle merge: `None`) or a ratio in (0, 1], as the command line
    /// and study.toml spell it; anything else is an error naming the allowed values.
    pub fn parse(text: &str) -> std::result::Result<Option<Self>, String> {
        match text {
            "auto" => Ok(Some(SaddleMerge::Auto)),
            "off" => Ok(None),
            r => r
                .parse::<f64>()
                .ok()
                .filter(|r| r.is_finite() && *r > 0.0 && *r <= 1.0)
                .map(|r| Some(SaddleMerge::Ratio(r)))
                .ok_or_else(|| format!("`{text}` is not `auto`, `off` or a ratio in (0, 1]")),
        }
    }

    /// The ratio given, `None` for [`SaddleMerge::Auto`].
    pub fn given(self) -> Option<f64> {
        match self {
            SaddleMerge::Auto => None,
            SaddleMerge::Ratio(r) => Some(r),
        }
    }
}

/// All parameters of [`segment`].
#[derive(Clone, Debug)]
pub struct SegmentParams {
    /// Percentile window (low, high) mapped to 0..1 before denoising; `None` keeps the raw
    /// grey values (Otsu is window-invariant, so this matters for the filters only).
    pub normalize: Option<(f64, f64)>,
    /// Denoising filter.
    pub denoise: Denoise,
    /// Threshold rule.
    pub threshold: Threshold,
    /// Solid is darker than pore (e.g. inverted reconstructions).
    pub dark_solid: bool,
    /// Fill enclosed pores (intra-grain voids) in the binary solid.
    pub fill_holes: bool,
    /// Remove solid objects smaller than this many voxels before the EDT (noise specks).
    pub min_object_voxels: u64,
    /// Binary opening radius in voxels of the finest spacing (`None` = no opening).
    pub opening_radius: Option<f64>,
    /// Gaussian smoothing of the EDT before the marker search, in voxels (PoreSpy SNOW uses
    /// 0.4); `None` = none.
    pub edt_sigma: Option<f64>,
    /// Marker rule.
    pub markers: Markers,
    /// Watershed connectivity (and of the h-maxima plateaus).
    pub connectivity: Connectivity,
    /// Compact-watershed weight (0 = classic).
    pub compactness: f64,
    /// Drop grains touching the volume faces.
    pub remove_border: bool,
    /// Drop grains with fewer voxels than this after the watershed.
    pub min_grain_voxels: u64,
    /// Merge grains whose spam over-segmentation coefficient exceeds this (after the saddle
    /// merge; [`DEFAULT_MERGE_OVER`] with h-maxima markers is spam's chain); `None` = off, the
    /// default.
    pub merge_over: Option<f64>,
    /// Merge neighbouring pieces whose boundary saddle on the distance map reaches a fraction
    /// of the smaller piece's maximum ([`crate::saddle`]); default [`SaddleMerge::Auto`],
    /// `None` = off.
    pub merge_saddle: Option<SaddleMerge>,
    /// Re-split grains whose spam under-segmentation coefficient exceeds this.
    pub resplit_under: Option<f64>,
    /// h (voxels) of the re-split markers.
    pub resplit_h: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            normalize: None,
            denoise: Denoise::Median(3),
            threshold: Threshold::Surface(None),
            dark_solid: false,
            fill_holes: true,
            min_object_voxels: 0,
            opening_radius: None,
            edt_sigma: None,
            markers: Markers::PeakLocalMax {
                min_distance: DEFAULT_MIN_DISTANCE,
                exclude_border: false,
            },
            connectivity: Connectivity::TwentySix,
            compactness: 0.0,
            remove_border: false,
            min_grain_voxels: 0,
            merge_over: None,
            merge_saddle: Some(SaddleMerge::Auto),
            resplit_under: None,
            resplit_h: 0.5,
        }
    }
}

/// Wall time of one step.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StepTime {
    /// Step name.
    pub step: String,
    /// Seconds.
    pub seconds: f64,
}

/// What [`segment`] did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SegmentSummary {
    /// Grains in the output.
    pub n_grains: u32,
    /// Solid voxels / all voxels after the binary clean-up.
    pub solid_fraction: f64,
    /// Threshold(s) in the grey units of the input (un-normalised).
    pub thresholds: Vec<f64>,
    /// Means of Otsu's two classes (darker, brighter) in input grey units, for
    /// [`Threshold::OtsuLevel`].
    pub class_means: Option<(f64, f64)>,
    /// How [`Threshold::Surface`] chose its threshold (phase levels, band, level), in input
    /// grey units.
    pub surface: Option<crate::threshold::SurfaceLevel>,
    /// Percentile window used, in input grey units.
    pub window: Option<(f64, f64)>,
    /// Watershed seeds.
    pub n_markers: u32,
    /// Voxels filled as holes.
    pub holes_filled: usize,
    /// Small solid objects removed before the EDT.
    pub small_objects_removed: usize,
    /// Grains removed because they touch the border.
    pub border_grains_removed: usize,
    /// Grains removed for being under `min_grain_voxels`.
    pub small_grains_removed: usize,
    /// Over-segmented pairs merged (saddle and spam merges together).
    pub merged: usize,
    /// How the saddle merge chose its ratio and what it merged.
    pub saddle: Option<crate::saddle::SaddleChoice>,
    /// Under-segmented grains re-split.
    pub resplit: usize,
    /// Notes on degenerate input (no solid, no pore, ...).
    pub warnings: Vec<String>,
    /// Wall time per step.
    pub timings: Vec<StepTime>,
}
