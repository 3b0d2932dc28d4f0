//! Selection and the shard plan: which grains are crushed, in which shard, and the cache of
//! the shared stages that lets shards and merges skip them.

use crate::config::StudyConfig;
use crate::error::{stage, StudyError};
use crate::reconstruct::Grains;
use crate::results::write_json;
use crate::results::StudyResults;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to run (not part of the results' identity).
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Keep finished grains of an earlier run with the same configuration.
    pub resume: bool,
    /// No progress bars.
    pub quiet: bool,
    /// What part of the study to run (all of it by default; see [`Part`]).
    pub part: Part,
}

/// Which part of a study a run does. A sharded study is one `Plan` run (the shared stages
/// once: reconstruction, measurement, selection, calibration), `Shard` runs that each crush
/// their share of the selected grains (any order, any machine sharing the folder), and one
/// `Merge` run that finds every grain crushed and writes the tables, figures and report,
/// exactly as one local run would.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Part {
    /// The whole study in one run.
    #[default]
    All,
    /// The shared stages, then `shards.json` (which selected grains each of n shards crushes).
    Plan {
        /// Shards to plan.
        shards: usize,
    },
    /// Crush the grains of shard `index` (0-based) of `shards`.
    Shard {
        /// This shard (0-based).
        index: usize,
        /// Shards in all.
        shards: usize,
    },
    /// The stages after the crush, refusing to start while a selected grain is not crushed.
    Merge,
}

/// What a finished study leaves on disk and in memory.
pub struct StudyOutput {
    /// Everything the study produced.
    pub results: StudyResults,
    /// Grains crushed by this run.
    pub n_crushed: usize,
    /// Grains whose crush failed.
    pub n_failed: usize,
    /// Grains taken from an earlier run.
    pub n_resumed: usize,
    /// Wall time (s).
    pub wall_s: f64,
    /// The report, when written.
    pub report: Option<PathBuf>,
}

/// The error for a selection that keeps no grain: the measured size range and the keys to
/// change, so that a scan of finer sand than the paper's does not end in an empty study.
pub(crate) fn empty_selection(grains: &Grains, lo: f64, hi: f64, drop_border: bool) -> StudyError {
    let mut d: Vec<f64> = grains.items.iter().map(|g| g.1.d_eq_m * 1e3).collect();
    d.sort_by(f64::total_cmp);
    let n_border = grains.items.iter().filter(|g| g.2).count();
    let border = if drop_border && n_border > 0 {
        format!(" ({n_border} touch the volume border and are dropped by select.drop_border)")
    } else {
        String::new()
    };
    stage("select")(format!(
        "no grain has d_eq in {:.3}-{:.3} mm: the {} measured grains span d_eq = {:.3}-{:.3} mm \
         (median {:.3} mm){border}; set select.d_min_mm / select.d_max_mm in the study config",
        lo * 1e3,
        hi * 1e3,
        d.len(),
        d[0],
        d[d.len() - 1],
        d[d.len() / 2],
    ))
}

/// The error a merge gives a selected grain without a result (it never crushes one).
pub(crate) const NOT_CRUSHED: &str = "not crushed: its shard has not run";

/// Stages `reconstruct` counts on the overall bar.
pub(crate) fn reconstruct_stages(cfg: &StudyConfig) -> usize {
    if cfg.input.meshes.is_some() {
        1
    } else if cfg.input.labels.is_some() {
        2
    } else {
        3
    }
}

/// What the reconstructed grains depend on; a cache with another key is stale.
pub(crate) fn grains_key(cfg: &StudyConfig) -> String {
    serde_json::to_string(&(
        env!("CARGO_PKG_VERSION"),
        &cfg.input,
        &cfg.segment,
        &cfg.measure,
        &cfg.fractal,
    ))
    .unwrap_or_default()
}

pub(crate) const GRAINS_CACHE: &str = "shards/grains.json";

/// The shared stages' result for the shards and the merge (lossless: float_roundtrip).
pub(crate) fn write_grains_cache(
    cfg: &StudyConfig,
    out: &Path,
    g: &Grains,
) -> Result<(), StudyError> {
    let path = out.join(GRAINS_CACHE);
    std::fs::create_dir_all(out.join("shards")).map_err(stage("plan"))?;
    let text = serde_json::to_string(&(grains_key(cfg), g)).map_err(stage("plan"))?;
    grainbreak_volume::atomic::write_atomic_bytes(&path, text.as_bytes())
        .map_err(|e| stage("plan")(format!("{}: {e}", path.display())))
}

pub(crate) fn read_grains_cache(cfg: &StudyConfig, out: &Path) -> Result<Grains, StudyError> {
    let path = out.join(GRAINS_CACHE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        stage("shards")(format!(
            "{}: {e}; plan the study first (grainbreak study CONFIG --out DIR --shards N)",
            path.display()
        ))
    })?;
    let (key, g): (String, Grains) = serde_json::from_str(&text)
        .map_err(|e| stage("shards")(format!("{}: {e}", path.display())))?;
    if key != grains_key(cfg) {
        return Err(stage("shards")(format!(
            "{} was planned with another configuration or grainbreak version; plan again",
            path.display()
        )));
    }
    Ok(g)
}

/// `shards.json`: which selected grains (labels) each shard crushes, round robin in the
/// selection's order.
pub(crate) fn write_plan(
    out: &Path,
    grains: &Grains,
    selected: &[usize],
    shards: usize,
    t0: Instant,
) -> Result<StudyOutput, StudyError> {
    if shards == 0 {
        return Err(stage::<String>("plan")(
            "the number of shards must be at least 1".into(),
        ));
    }
    // No empty shards: at most one per selected grain.
    let shards = shards.min(selected.len()).max(1);
    let lists: Vec<Vec<u32>> = (0..shards)
        .map(|k| {
            selected
                .iter()
                .enumerate()
                .filter(|(j, _)| j % shards == k)
                .map(|(_, &i)| grains.items[i].0)
                .collect()
        })
        .collect();
    let plan = serde_json::json!({
        "n_shards": shards,
        "n_selected": selected.len(),
        "shards": lists,
    });
    write_json(&out.join("shards.json"), &plan)?;
    Ok(StudyOutput {
        results: StudyResults::default(),
        n_crushed: 0,
        n_failed: 0,
        n_resumed: 0,
        wall_s: t0.elapsed().as_secs_f64(),
        report: None,
    })
}
