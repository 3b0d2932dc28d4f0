//! The classical pipeline chunk by chunk with halos, for volumes larger than memory.
//!
//! The volume is cut into core boxes; each is processed with a halo of `halo` voxels on every
//! side (clamped to the volume) by the same functions as [`crate::pipeline::segment`]:
//! denoise, threshold, binary clean-up, EDT, markers, watershed. Only the core's
//! voxels are kept. Three passes:
//!
//! 1. **Threshold** (the surface threshold, Otsu and its iso level): the denoised cores'
//!    histograms are summed into the histogram the in-memory pipeline would build (per-integer
//!    bins between the global minimum and maximum for integer data, 256 bins for floats — a
//!    second sweep for floats, whose bin edges need the global range first); the surface
//!    threshold adds one more sweep for the phases' interior histograms (each core denoised
//!    with a one-voxel ring, so its 3x3x3 test sees what the whole volume shows).
//! 2. **Labels**: every marker gets a global name, the raster index of its first voxel in the
//!    whole volume. Two chunks that see the same grain see the same marker (the halo holds all
//!    of it), so they give its voxels the same name and a grain crossing a chunk border is one
//!    label without any merge step. The cores' labels go to the [`LabelStore`] as chunk-local
//!    numbers with a table to the names; voxel counts, volume-border contact and the face
//!    contacts between names (spam's contact areas) are summed over cores, and so are, by
//!    maximum, each name's largest distance and each contact's highest saddle (the saddle
//!    merge's graph: a core's distances equal the whole volume's, the halo holds the nearest
//!    pore).
//! 3. **Post-processing and numbering**, on those tables alone: the saddle merge (its ratio
//!    chosen from the whole volume's pairs, as in memory) or spam's over-segmentation merge,
//!    border and small-grain removal, and sequential numbering in increasing name order, which
//!    is the in-memory order (markers are numbered in raster order of their first voxel); then
//!    each core is read back, renumbered and written.
//!
//! Why this equals the in-memory result: each step's decision at a voxel depends on a bounded
//! neighbourhood — the filter radius, the distance to the nearest pore (at most the largest
//! inscribed radius r_max), and for the flood the extent of the voxel's grain around its marker.
//! A halo of 4 r_max covers grains up to an aspect ratio of about 3 (marker to farthest voxel
//! 3 r_max, plus r_max for the marker's own distance values). With `halo: None` the halo is
//! chosen that way: a first guess from the distance maps of [`HALO_SAMPLES`] chunks spread
//! over the volume, then the labels pass measures r_max in every core and runs again with a
//! wider halo when the guess was too narrow. Where they can differ: ties of the flood at
//! watershed lines (queue order differs between a chunk and the whole volume), holes larger
//! than the halo (filled in memory, not in a chunk), and grains longer than the halo.
//! `tests/chunked.rs` measures the agreement (ARI, grain count).
//!
//! **Resuming.** A store that keeps records ([`LabelStore::save_record`]) lets an interrupted
//! run go on where it stopped: the threshold, the halo, and for every chunk whose labels are
//! stored the chunk's contribution to the tables are saved as records after the labels they
//! describe, and a run handed the same store takes them instead of recomputing. A core
//! interrupted while being renumbered is recomputed (the labels pass is deterministic)
//! before it is renumbered again. The result equals an uninterrupted run's.
//!
//! Not supported chunk by chunk (an error names the option): percentile normalisation,
//! multi-level Otsu, peak_local_max with `exclude_border`, `merge_over` together with
//! `merge_saddle`, and `resplit_under`.

mod decide;
mod labels;
mod plan;
mod threshold;

pub use plan::plan;

use decide::decide;
use labels::{label_chunk, labels_pass, sample_inscribed_radius};
use plan::chunks;
use threshold::{denoise_reach, global_threshold};

use crate::error::{Result, SegmentError};
use crate::grey::Grey;
use crate::grid::{check_spacing, Shape};
use crate::pipeline::{Clock, Markers, SegmentParams, SegmentSummary, StepTime, Threshold};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// A grey volume read box by box.
pub trait BlockSource<T: Grey>: Sync {
    /// (z, y, x) voxels.
    fn shape(&self) -> Shape;
    /// The voxels of the box `lo..hi` (half-open on every axis), C order.
    fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> std::result::Result<Vec<T>, String>;
}

/// Where the chunked pipeline keeps its labels: it writes each core once with chunk-local
/// numbers, reads it back and writes it again with the final ones.
pub trait LabelStore {
    /// Store the labels of the box `lo..hi`, C order.
    fn write_box(
        &mut self,
        lo: [usize; 3],
        hi: [usize; 3],
        data: &[u32],
    ) -> std::result::Result<(), String>;
    /// The labels of the box `lo..hi` as last written.
    fn read_box(&mut self, lo: [usize; 3], hi: [usize; 3])
        -> std::result::Result<Vec<u32>, String>;
    /// Called before a labels pass with its core box (a store may start afresh and chunk its
    /// storage to fit: every write is then one whole core).
    fn begin(&mut self, _core: [usize; 3]) -> std::result::Result<(), String> {
        Ok(())
    }
    /// The record saved under `name` by an earlier, interrupted run into this store; `None`
    /// where there is none (a store that keeps no records cannot resume).
    fn load_record(&mut self, _name: &str) -> std::result::Result<Option<String>, String> {
        Ok(None)
    }
    /// Keep a small text record with the labels; a record is saved only after the labels it
    /// describes are stored, so that a record found on resume vouches for them. Records
    /// outlive [`LabelStore::begin`].
    fn save_record(&mut self, _name: &str, _text: &str) -> std::result::Result<(), String> {
        Ok(())
    }
}

/// A grey volume in memory as a [`BlockSource`].
pub struct SliceSource<'a, T> {
    /// C-order voxels.
    pub data: &'a [T],
    /// (z, y, x).
    pub shape: Shape,
}

impl<T: Grey> BlockSource<T> for SliceSource<'_, T> {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> std::result::Result<Vec<T>, String> {
        Ok(copy_box(self.data, self.shape, lo, hi))
    }
}

/// Labels in memory as a [`LabelStore`] (tests, and volumes that fit).
pub struct VecStore {
    /// C-order labels of the whole volume.
    pub labels: Vec<u32>,
    /// (z, y, x).
    pub shape: Shape,
    /// Records by name ([`LabelStore::save_record`]): a run handed the same store after an
    /// error resumes.
    pub records: BTreeMap<String, String>,
}

impl VecStore {
    /// A store of zeros.
    pub fn new(shape: Shape) -> VecStore {
        VecStore {
            labels: vec![0; shape[0] * shape[1] * shape[2]],
            shape,
            records: BTreeMap::new(),
        }
    }
}

impl LabelStore for VecStore {
    fn write_box(
        &mut self,
        lo: [usize; 3],
        hi: [usize; 3],
        data: &[u32],
    ) -> std::result::Result<(), String> {
        let [_, ny, nx] = self.shape;
        let w = hi[2] - lo[2];
        let mut k = 0;
        for z in lo[0]..hi[0] {
            for y in lo[1]..hi[1] {
                let i = (z * ny + y) * nx + lo[2];
                self.labels[i..i + w].copy_from_slice(&data[k..k + w]);
                k += w;
            }
        }
        Ok(())
    }
    fn read_box(
        &mut self,
        lo: [usize; 3],
        hi: [usize; 3],
    ) -> std::result::Result<Vec<u32>, String> {
        Ok(copy_box(&self.labels, self.shape, lo, hi))
    }
    fn load_record(&mut self, name: &str) -> std::result::Result<Option<String>, String> {
        Ok(self.records.get(name).cloned())
    }
    fn save_record(&mut self, name: &str, text: &str) -> std::result::Result<(), String> {
        self.records.insert(name.to_string(), text.to_string());
        Ok(())
    }
}

pub(super) fn copy_box<T: Copy>(
    data: &[T],
    shape: Shape,
    lo: [usize; 3],
    hi: [usize; 3],
) -> Vec<T> {
    let [_, ny, nx] = shape;
    let w = hi[2] - lo[2];
    let mut out = Vec::with_capacity((hi[0] - lo[0]) * (hi[1] - lo[1]) * w);
    for z in lo[0]..hi[0] {
        for y in lo[1]..hi[1] {
            let i = (z * ny + y) * nx + lo[2];
            out.extend_from_slice(&data[i..i + w]);
        }
    }
    out
}

/// How the volume is cut.
#[derive(Clone, Copy, Debug)]
pub struct ChunkOptions {
    /// Bytes the chunk buffers may take (the plan uses [`BUDGET_FRACTION`] of it: the rest is
    /// left to the tables, the store's buffers and the allocator).
    pub memory_limit: u64,
    /// Halo in voxels; `None`: chosen from the largest inscribed radius (module docs).
    pub halo: Option<usize>,
    /// Core box (z, y, x) instead of the one the memory limit gives (tests, benchmarks).
    pub core: Option<[usize; 3]>,
    /// Core edges are multiples of this where the volume is larger (the store's chunk shape,
    /// so that each write covers whole stored chunks).
    pub align: [usize; 3],
}

/// Record names ([`LabelStore::save_record`]) of the run's inputs and parameters, the global threshold, the halo chosen and
/// the plan of the labels pass the stored labels belong to.
const RUN_RECORD: &str = "run";
const THRESHOLD_RECORD: &str = "threshold";
const HALO_RECORD: &str = "halo";
const PASS_RECORD: &str = "pass";

#[derive(serde::Serialize, serde::Deserialize)]
struct ThresholdRecord {
    threshold: f64,
    thresholds: Vec<f64>,
    class_means: Option<(f64, f64)>,
    #[serde(default)]
    surface: Option<crate::threshold::SurfaceLevel>,
}

/// Share of the memory limit the chunk buffers are planned to use.
pub const BUDGET_FRACTION: f64 = 0.6;
/// First halo of the automatic choice, voxels.
pub const AUTO_HALO_START: usize = 24;
/// Chunks whose largest inscribed radius sets the automatic halo before the labels pass.
pub const HALO_SAMPLES: usize = 3;

/// How the volume was cut.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct ChunkPlan {
    /// Core box (z, y, x), voxels.
    pub core: [usize; 3],
    /// Halo, voxels.
    pub halo: usize,
    /// Chunks along (z, y, x).
    pub grid: [usize; 3],
    /// Estimated peak bytes of one chunk's buffers.
    pub chunk_bytes: u64,
}

/// Result of [`segment_chunked`]: the in-memory summary's fields plus the plan.
#[derive(Clone, Debug)]
pub struct ChunkedSummary {
    /// As [`crate::pipeline::segment`] reports (steps timed in sum over chunks).
    pub summary: SegmentSummary,
    /// The plan of the last labels pass.
    pub plan: ChunkPlan,
    /// Largest distance to the pore found in a core, voxels of the finest spacing.
    pub max_inscribed_radius: f64,
    /// Labels passes run again with a wider halo.
    pub halo_restarts: usize,
    /// Chunks of the last labels pass taken from the records of an interrupted run.
    pub resumed_chunks: usize,
}

/// Bytes per voxel of a chunk at its peak: the grey box and its denoised copy, then mask,
/// distance map, labels and the flood's queues (the in-memory pipeline measures about 10
/// bytes/voxel after the grey volume is freed; a chunk keeps its grey box until the mask is
/// made, hence the two grey terms on top).
pub fn bytes_per_voxel(grey_bytes: usize) -> u64 {
    2 * grey_bytes as u64 + 14
}

fn unsupported(name: &'static str, why: &str) -> SegmentError {
    SegmentError::InvalidParameter {
        name,
        reason: format!("{why} is not available chunk by chunk; segment in memory (a larger --memory-limit) or convert the volume"),
    }
}

fn check_supported(params: &SegmentParams) -> Result<()> {
    if params.normalize.is_some() {
        return Err(unsupported("normalize", "percentile normalisation"));
    }
    if matches!(params.threshold, Threshold::MultiOtsu { .. }) {
        return Err(unsupported("threshold", "multi-level Otsu"));
    }
    if matches!(
        params.markers,
        Markers::PeakLocalMax {
            exclude_border: true,
            ..
        }
    ) {
        // A chunk's box is not the volume's: its faces are not the border to exclude.
        return Err(unsupported(
            "exclude_border",
            "peak_local_max with exclude_border",
        ));
    }
    if params.merge_saddle.is_some() && params.merge_over.is_some() {
        return Err(unsupported(
            "merge_over",
            "spam's merge after the saddle merge",
        ));
    }
    if params.resplit_under.is_some() {
        return Err(unsupported(
            "resplit_under",
            "the under-segmentation re-split",
        ));
    }
    Ok(())
}

/// Progress: `(pass, chunks done, chunks in the pass)`.
pub type ChunkProgress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

pub(super) fn src_err(e: String) -> SegmentError {
    SegmentError::InvalidParameter {
        name: "volume",
        reason: format!("reading a chunk: {e}"),
    }
}

pub(super) fn store_err(e: String) -> SegmentError {
    SegmentError::InvalidParameter {
        name: "labels",
        reason: format!("storing a chunk: {e}"),
    }
}

/// Segments the volume of `src` chunk by chunk (module docs) into `store`, with the same
/// parameters as [`crate::pipeline::segment`]. `store` ends up holding the final labels
/// (0 = pore, grains 1..=n).
///
/// # Examples
///
/// Two bright balls on a dark background, cut into cores of 16 voxels: the same two grains
/// as in memory.
///
/// ```
/// use grainbreak_segment::chunked::{segment_chunked, ChunkOptions, SliceSource, VecStore};
/// use grainbreak_segment::pipeline::SegmentParams;
/// let shape = [24, 24, 48];
/// let mut grey = vec![20u8; 24 * 24 * 48];
/// for z in 0..24 {
///     for y in 0..24 {
///         for x in 0..48 {
///             let d = |cx: f64| ((z as f64 - 11.5).powi(2) + (y as f64 - 11.5).powi(2)
///                 + (x as f64 - cx).powi(2)).sqrt();
///             if d(12.0) < 8.0 || d(34.0) < 8.0 {
///                 grey[(z * 24 + y) * 48 + x] = 200;
///             }
///         }
///     }
/// }
/// let opts = ChunkOptions { memory_limit: 1 << 30, halo: None, core: Some([16; 3]), align: [1; 3] };
/// let mut store = VecStore::new(shape);
/// let s = segment_chunked(&SliceSource { data: &grey, shape }, [1.0; 3],
///     &SegmentParams::default(), &opts, &mut store, &|_, _, _| {}).unwrap();
/// assert_eq!(s.summary.n_grains, 2);
/// assert_eq!(store.labels[(12 * 24 + 12) * 48 + 12], 1);
/// assert_eq!(store.labels[(12 * 24 + 12) * 48 + 34], 2);
/// ```
pub fn segment_chunked<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    opts: &ChunkOptions,
    store: &mut dyn LabelStore,
    progress: ChunkProgress,
) -> Result<ChunkedSummary> {
    check_supported(params)?;
    check_spacing(spacing)?;
    let shape = src.shape();
    if shape.contains(&0) {
        return Err(SegmentError::Empty(shape));
    }
    let n_total = shape.iter().map(|&v| v as u64).product::<u64>();
    let grey_bytes = std::mem::size_of::<T>();
    let reach =
        denoise_reach(params, spacing) + params.opening_radius.map_or(0, |r| r.ceil() as usize) + 2;
    let mut halo = opts.halo.unwrap_or(AUTO_HALO_START).max(reach);
    let mut summary = SegmentSummary::default();
    let mut timings: BTreeMap<String, f64> = BTreeMap::new();
    let mut step_order: Vec<String> = Vec::new();

    // Pass 1: the global threshold.
    let t0 = std::time::Instant::now();
    let p0 = plan(shape, grey_bytes, reach, opts)?;
    // The records of a store describe one run: a store holding another run's records would
    // otherwise lend it their threshold and labels.
    let run = format!(
        "{} {shape:?} {spacing:?} {grey_bytes} {params:?} {:?} {:?} {:?}",
        env!("CARGO_PKG_VERSION"),
        opts.halo,
        opts.core,
        opts.align
    );
    match store.load_record(RUN_RECORD).map_err(store_err)? {
        Some(r) if r != run => {
            return Err(store_err(
                "the label store holds the records of a run with other inputs or parameters".into(),
            ))
        }
        Some(_) => {}
        None => store.save_record(RUN_RECORD, &run).map_err(store_err)?,
    }
    let kept = store
        .load_record(THRESHOLD_RECORD)
        .map_err(store_err)?
        .and_then(|t| serde_json::from_str::<ThresholdRecord>(&t).ok());
    let thr = match kept {
        Some(r) => {
            summary.thresholds = r.thresholds;
            summary.class_means = r.class_means;
            summary.surface = r.surface;
            r.threshold
        }
        None => {
            let thr = global_threshold(src, spacing, params, &p0, reach, &mut summary, progress)?;
            let r = ThresholdRecord {
                threshold: thr,
                thresholds: summary.thresholds.clone(),
                class_means: summary.class_means,
                surface: summary.surface,
            };
            let text = serde_json::to_string(&r).map_err(|e| store_err(e.to_string()))?;
            store
                .save_record(THRESHOLD_RECORD, &text)
                .map_err(store_err)?;
            thr
        }
    };
    add_time(
        &mut timings,
        &mut step_order,
        &[StepTime {
            step: "threshold".into(),
            seconds: t0.elapsed().as_secs_f64(),
        }],
    );

    // The halo's first guess from a few chunks, then pass 2: labels, again with a wider
    // halo if the grains turn out wider than it.
    let kept_halo = store
        .load_record(HALO_RECORD)
        .map_err(store_err)?
        .and_then(|t| t.trim().parse::<usize>().ok());
    if let Some(h) = kept_halo.filter(|_| opts.halo.is_none()) {
        halo = halo.max(h);
    } else if opts.halo.is_none() {
        let t1 = std::time::Instant::now();
        let pl = plan(shape, grey_bytes, halo, opts)?;
        let r = sample_inscribed_radius(src, spacing, params, &pl, thr, HALO_SAMPLES)?;
        halo = halo.max((4.0 * r).ceil() as usize + 2);
        store
            .save_record(HALO_RECORD, &halo.to_string())
            .map_err(store_err)?;
        add_time(
            &mut timings,
            &mut step_order,
            &[StepTime {
                step: "halo_estimate".into(),
                seconds: t1.elapsed().as_secs_f64(),
            }],
        );
    }
    let mut restarts = 0;
    let (tables, pl, r_max, resumed) = loop {
        let pl = plan(shape, grey_bytes, halo, opts)?;
        // A pass of the same plan as the interrupted run's keeps its stored labels; any
        // other starts the store afresh (its records of other halos are then ignored).
        let pass = format!("{:?} {}", pl.core, pl.halo);
        if store
            .load_record(PASS_RECORD)
            .map_err(store_err)?
            .as_deref()
            != Some(pass.as_str())
        {
            store.begin(pl.core).map_err(store_err)?;
            store.save_record(PASS_RECORD, &pass).map_err(store_err)?;
        }
        let mut chunk_summary = SegmentSummary::default();
        let (tables, r_max, resumed, t) = labels_pass(
            src,
            spacing,
            params,
            &pl,
            thr,
            store,
            &mut chunk_summary,
            progress,
        )?;
        let need = (4.0 * r_max).ceil() as usize + 2;
        if opts.halo.is_none() && need > halo && restarts < 2 {
            halo = need.max(reach);
            restarts += 1;
            store
                .save_record(HALO_RECORD, &halo.to_string())
                .map_err(store_err)?;
            continue;
        }
        add_time(&mut timings, &mut step_order, &t);
        if need > halo {
            summary.warnings.push(format!(
                "the largest inscribed radius is {r_max:.1} voxels: a halo of {halo} voxels \
                 may cut grains longer than {} voxels (4 r_max = {need} is safe)",
                halo
            ));
        }
        summary.holes_filled = chunk_summary.holes_filled;
        summary.small_objects_removed = chunk_summary.small_objects_removed;
        for w in chunk_summary.warnings {
            if !summary.warnings.contains(&w) {
                summary.warnings.push(w);
            }
        }
        break (tables, pl, r_max, resumed);
    };
    summary.solid_fraction = tables.n_solid as f64 / n_total as f64;
    if tables.n_solid == 0 {
        summary
            .warnings
            .push("no solid voxel after thresholding: the output has no grain".into());
    }

    // Pass 3: decisions on the tables, then renumbering.
    let t3 = std::time::Instant::now();
    let (final_of_key, n) = decide(&tables, shape, spacing, params, &mut summary)?;
    let cs = chunks(shape, pl.core, pl.halo);
    let noop = |_: &str| {};
    let mut clock = Clock::new(&noop);
    for (ci, c) in cs.iter().enumerate() {
        progress("renumber", ci, cs.len());
        let (started, done) = (
            format!("renumber-start-c{ci}"),
            format!("renumber-done-c{ci}"),
        );
        if store.load_record(&done).map_err(store_err)?.is_some() {
            continue;
        }
        if store.load_record(&started).map_err(store_err)?.is_some() {
            // Interrupted while writing this core: part of it may hold final numbers and part
            // chunk-local ones, which cannot be told apart. Its chunk-local labels again.
            let (out, _) = label_chunk(src, spacing, params, c, thr, &mut clock)?;
            store.write_box(c.lo, c.hi, &out).map_err(store_err)?;
        }
        store.save_record(&started, "").map_err(store_err)?;
        let keys = &tables.chunk_keys[ci];
        let map: Vec<u32> = std::iter::once(0)
            .chain(
                keys.iter()
                    .map(|k| final_of_key.get(k).copied().unwrap_or(0)),
            )
            .collect();
        let mut lab = store.read_box(c.lo, c.hi).map_err(store_err)?;
        // A label beyond the chunk's table means stored labels that no labels pass wrote
        // (a damaged partial store): an error, not a panic or a silent 0.
        if let Some(&bad) = lab.iter().find(|&&l| l as usize >= map.len()) {
            return Err(store_err(format!(
                "the stored labels of chunk {ci} hold label {bad}, beyond its {} labels: the \
                 partial labels are damaged (remove them and run again)",
                map.len() - 1
            )));
        }
        lab.par_iter_mut().for_each(|l| *l = map[*l as usize]);
        store.write_box(c.lo, c.hi, &lab).map_err(store_err)?;
        store.save_record(&done, "").map_err(store_err)?;
    }
    progress("renumber", cs.len(), cs.len());
    add_time(
        &mut timings,
        &mut step_order,
        &[StepTime {
            step: "renumber".into(),
            seconds: t3.elapsed().as_secs_f64(),
        }],
    );
    summary.n_grains = n;
    summary.timings = step_order
        .iter()
        .map(|s| StepTime {
            step: s.clone(),
            seconds: timings[s],
        })
        .collect();
    Ok(ChunkedSummary {
        summary,
        plan: pl,
        max_inscribed_radius: r_max,
        halo_restarts: restarts,
        resumed_chunks: resumed,
    })
}

fn add_time(timings: &mut BTreeMap<String, f64>, order: &mut Vec<String>, t: &[StepTime]) {
    for s in t {
        if !timings.contains_key(&s.step) {
            order.push(s.step.clone());
        }
        *timings.entry(s.step.clone()).or_default() += s.seconds;
    }
}
