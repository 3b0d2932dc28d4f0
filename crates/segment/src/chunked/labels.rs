//! Pass 2: each chunk segmented with its halo; the core's labels stored with chunk-local
//! numbers and the tables (names, sizes, border contact, face contacts) summed.

use super::plan::{box_shape, chunks, Chunk};
use super::threshold::{denoise_box, Denoised};
use super::{src_err, store_err, BlockSource, ChunkPlan, ChunkProgress, LabelStore};
use crate::error::Result;
use crate::grey::{check_finite, Grey};
use crate::pipeline::{clean_mask, flood, Clock, Flood, SegmentParams, SegmentSummary, StepTime};
use crate::threshold::binarize;
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};

/// What the labels pass leaves: per chunk, the name of each chunk-local label; per name, the
/// voxel count, whether it touches the volume's faces and its largest distance to the pore;
/// face contacts between names and the highest distance-map saddle on them (the saddle
/// merge's graph, [`crate::saddle::SaddleGraph`], by name).
pub(super) struct Tables {
    pub(super) chunk_keys: Vec<Vec<u64>>,
    pub(super) sizes: HashMap<u64, u64>,
    pub(super) border: HashSet<u64>,
    pub(super) contacts: HashMap<(u64, u64), [u64; 3]>,
    pub(super) max_dist: HashMap<u64, f32>,
    pub(super) saddles: HashMap<(u64, u64), f32>,
    pub(super) n_solid: u64,
}

/// The cleaned solid mask of a chunk's halo box (denoise, threshold, fill holes, small
/// objects, opening), as the in-memory pipeline makes it.
fn chunk_mask<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    c: &Chunk,
    thr: f64,
    clock: &mut Clock,
    summary: &mut SegmentSummary,
) -> Result<Vec<bool>> {
    let es = box_shape(c.elo, c.ehi);
    let grey = src.read_box(c.elo, c.ehi).map_err(src_err)?;
    check_finite(&grey)?;
    let mut mask = match denoise_box(grey, es, spacing, params)? {
        Denoised::Grey(v) => binarize(&v, thr),
        Denoised::F32(v) => binarize(&v, thr),
    };
    if params.dark_solid {
        mask.par_iter_mut().for_each(|m| *m = !*m);
    }
    clean_mask(mask, es, spacing, params, clock, summary)
}

/// The largest distance to the pore in the cores of `n` chunks spread over the volume (the
/// first, the last and evenly between): the halo's first guess, so that the labels pass
/// rarely has to run again.
pub(super) fn sample_inscribed_radius<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    pl: &ChunkPlan,
    thr: f64,
    n: usize,
) -> Result<f64> {
    let cs = chunks(src.shape(), pl.core, pl.halo);
    let noop = |_: &str| {};
    let mut clock = Clock::new(&noop);
    let (rel, _) = crate::grid::relative_spacing(spacing);
    let mut r_max = 0f64;
    let picks: Vec<usize> = if cs.len() <= n {
        (0..cs.len()).collect()
    } else {
        (0..n)
            .map(|k| k * (cs.len() - 1) / (n - 1).max(1))
            .collect()
    };
    for &ci in &picks {
        let c = &cs[ci];
        let mut sum = SegmentSummary::default();
        let mask = chunk_mask(src, spacing, params, c, thr, &mut clock, &mut sum)?;
        if mask.iter().all(|&m| m) || !mask.iter().any(|&m| m) {
            continue;
        }
        let es = box_shape(c.elo, c.ehi);
        let dist = crate::edt::distance_transform_edt(&mask, es, rel)?;
        let off: [usize; 3] = std::array::from_fn(|k| c.lo[k] - c.elo[k]);
        for z in 0..c.hi[0] - c.lo[0] {
            for y in 0..c.hi[1] - c.lo[1] {
                let row = ((z + off[0]) * es[1] + y + off[1]) * es[2] + off[2];
                for &d in &dist[row..row + c.hi[2] - c.lo[2]] {
                    r_max = r_max.max(d as f64);
                }
            }
        }
    }
    Ok(r_max)
}

/// Face contacts along z, y, x of two names in one core, and the highest saddle on them.
type PairFaces = ([u64; 3], f32);

/// What one chunk adds to the [`Tables`], kept as a record in the store so that a resumed
/// run need not segment the chunk again (its labels are already stored).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct ChunkRecord {
    /// The name of each chunk-local label 1..=n.
    keys: Vec<u64>,
    /// Core voxels per chunk-local label.
    sizes: Vec<u64>,
    /// Names touching the volume's faces in this core.
    border: Vec<u64>,
    /// (name, name, face contacts along z, y, x) from this core, sorted.
    contacts: Vec<(u64, u64, [u64; 3])>,
    /// Largest distance to the pore of each chunk-local label in this core (as `keys`).
    max_dist: Vec<f32>,
    /// (name, name, highest saddle on their faces in this core), sorted.
    saddles: Vec<(u64, u64, f32)>,
    /// The largest distance to the pore in this core, voxels.
    r_max: f64,
    holes_filled: usize,
    small_objects_removed: usize,
    warnings: Vec<String>,
}

/// Name of the record of chunk `ci` in a labels pass with halo `halo`: a pass with another
/// halo stores other labels, so its records must not be taken for this one's.
fn record_name(halo: usize, ci: usize) -> String {
    // v2: records carry the saddle graph; a v1 record (without it) is not taken.
    format!("labels-v2-h{halo}-c{ci}")
}

/// Segments chunk `c` with its halo: the core's labels with chunk-local numbers, and the
/// chunk's record. Deterministic, so that renumbering can recompute a core that an
/// interruption left half written.
pub(super) fn label_chunk<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    c: &Chunk,
    thr: f64,
    clock: &mut Clock,
) -> Result<(Vec<u32>, ChunkRecord)> {
    let shape = src.shape();
    let [_, ny, nx] = shape;
    let es = box_shape(c.elo, c.ehi);
    let mut cs_sum = SegmentSummary::default();
    let mask = chunk_mask(src, spacing, params, c, thr, clock, &mut cs_sum)?;
    let off: [usize; 3] = std::array::from_fn(|k| c.lo[k] - c.elo[k]);
    let core = box_shape(c.lo, c.hi);
    let eidx =
        |z: usize, y: usize, x: usize| ((z + off[0]) * es[1] + y + off[1]) * es[2] + x + off[2];
    let n_ext_solid = mask.par_iter().filter(|&&m| m).count();
    // Names: the global raster index of each label's marker's first voxel (the order in
    // which the in-memory pipeline numbers its markers).
    let ext_global = |i: usize| -> u64 {
        let (z, r) = (i / (es[1] * es[2]), i % (es[1] * es[2]));
        let (y, x) = (r / es[2], r % es[2]);
        (((c.elo[0] + z) * ny + c.elo[1] + y) * nx + c.elo[2] + x) as u64
    };
    let mut r_max = 0f64;
    let mut dist: Vec<f32> = Vec::new();
    let (lab, name): (Vec<u32>, Vec<u64>) = if n_ext_solid == 0 {
        (vec![0; mask.len()], vec![u64::MAX])
    } else if n_ext_solid == mask.len() {
        cs_sum.warnings.push(
            "a chunk with its halo is all solid: its grain is cut at the chunk's borders \
             (a larger --memory-limit gives larger chunks)"
                .into(),
        );
        (vec![1; mask.len()], vec![u64::MAX, ext_global(0)])
    } else {
        let Flood {
            labels,
            neg_dist,
            seeds,
            ..
        } = flood(&mask, es, spacing, params, clock, &mut cs_sum, true)?;
        for z in 0..core[0] {
            for y in 0..core[1] {
                for x in 0..core[2] {
                    r_max = r_max.max(-neg_dist[eidx(z, y, x)] as f64);
                }
            }
        }
        let name = std::iter::once(u64::MAX)
            .chain(seeds.iter().map(|&i| ext_global(i)))
            .collect();
        dist = neg_dist;
        dist.par_iter_mut().for_each(|d| *d = -*d);
        (labels, name)
    };
    drop(mask);
    let n_lab = name.len() - 1;
    // Core: chunk-local numbers, sizes, border contact, face contacts.
    let mut local = vec![0u32; n_lab + 1];
    let mut keys: Vec<u64> = Vec::new();
    let mut sizes: Vec<u64> = Vec::new();
    let mut border: HashSet<u64> = HashSet::new();
    let mut out = vec![0u32; core[0] * core[1] * core[2]];
    // Per touching pair of names: face contacts along z, y, x and the highest saddle, in one
    // entry so that a boundary face costs one lookup.
    let mut contacts: HashMap<(u64, u64), PairFaces> = HashMap::new();
    let mut max_dist: Vec<f32> = Vec::new();
    // An all-solid chunk has no distance map (every distance is unbounded); 0 stands in.
    let d_at = |i: usize| dist.get(i).copied().unwrap_or(0.0);
    let mut k = 0;
    for z in 0..core[0] {
        let gz = c.lo[0] + z;
        for y in 0..core[1] {
            let gy = c.lo[1] + y;
            for x in 0..core[2] {
                let gx = c.lo[2] + x;
                let i = eidx(z, y, x);
                let l = lab[i];
                if l != 0 {
                    if local[l as usize] == 0 {
                        keys.push(name[l as usize]);
                        sizes.push(0);
                        max_dist.push(0.0);
                        local[l as usize] = keys.len() as u32;
                    }
                    let li = local[l as usize];
                    sizes[li as usize - 1] += 1;
                    let di = d_at(i);
                    let md = &mut max_dist[li as usize - 1];
                    *md = md.max(di);
                    out[k] = li;
                    let a = name[l as usize];
                    if gz == 0
                        || gz + 1 == shape[0]
                        || gy == 0
                        || gy + 1 == ny
                        || gx == 0
                        || gx + 1 == nx
                    {
                        border.insert(a);
                    }
                    let mut touch = |j: usize, axis: usize| {
                        let m = lab[j];
                        if m != 0 && m != l {
                            let b = name[m as usize];
                            if a != b {
                                let e = contacts.entry((a.min(b), a.max(b))).or_default();
                                e.0[axis] += 1;
                                e.1 = e.1.max(di.min(d_at(j)));
                            }
                        }
                    };
                    if gx + 1 < nx {
                        touch(i + 1, 2);
                    }
                    if gy + 1 < ny {
                        touch(i + es[2], 1);
                    }
                    if gz + 1 < shape[0] {
                        touch(i + es[1] * es[2], 0);
                    }
                }
                k += 1;
            }
        }
    }
    let mut border: Vec<u64> = border.into_iter().collect();
    border.sort_unstable();
    let mut pairs: Vec<((u64, u64), PairFaces)> = contacts.into_iter().collect();
    pairs.sort_unstable_by_key(|p| p.0);
    let contacts: Vec<(u64, u64, [u64; 3])> =
        pairs.iter().map(|&((a, b), (c, _))| (a, b, c)).collect();
    let saddles: Vec<(u64, u64, f32)> = pairs.iter().map(|&((a, b), (_, s))| (a, b, s)).collect();
    let rec = ChunkRecord {
        keys,
        sizes,
        border,
        contacts,
        max_dist,
        saddles,
        r_max,
        holes_filled: cs_sum.holes_filled,
        small_objects_removed: cs_sum.small_objects_removed,
        warnings: cs_sum.warnings,
    };
    Ok((out, rec))
}

/// Segments every chunk into `store` and sums the tables. A chunk whose record the store
/// already holds for this halo (an interrupted run, resumed) is taken from the record: its
/// labels were stored before the record was.
#[allow(clippy::too_many_arguments)]
pub(super) fn labels_pass<T: Grey>(
    src: &dyn BlockSource<T>,
    spacing: [f64; 3],
    params: &SegmentParams,
    pl: &ChunkPlan,
    thr: f64,
    store: &mut dyn LabelStore,
    summary: &mut SegmentSummary,
    progress: ChunkProgress,
) -> Result<(Tables, f64, usize, Vec<StepTime>)> {
    let cs = chunks(src.shape(), pl.core, pl.halo);
    let mut t = Tables {
        chunk_keys: Vec::with_capacity(cs.len()),
        sizes: HashMap::new(),
        border: HashSet::new(),
        contacts: HashMap::new(),
        max_dist: HashMap::new(),
        saddles: HashMap::new(),
        n_solid: 0,
    };
    let mut r_max = 0f64;
    let mut resumed = 0;
    let noop = |_: &str| {};
    let mut clock = Clock::new(&noop);
    for (ci, c) in cs.iter().enumerate() {
        progress("labels", ci, cs.len());
        let rname = record_name(pl.halo, ci);
        let kept = store
            .load_record(&rname)
            .map_err(store_err)?
            .and_then(|text| serde_json::from_str::<ChunkRecord>(&text).ok())
            .filter(|r| r.keys.len() == r.sizes.len() && r.keys.len() == r.max_dist.len());
        let rec = match kept {
            Some(r) => {
                resumed += 1;
                r
            }
            None => {
                let (out, r) = label_chunk(src, spacing, params, c, thr, &mut clock)?;
                store.write_box(c.lo, c.hi, &out).map_err(store_err)?;
                let text = serde_json::to_string(&r).map_err(|e| store_err(e.to_string()))?;
                store.save_record(&rname, &text).map_err(store_err)?;
                r
            }
        };
        r_max = r_max.max(rec.r_max);
        summary.holes_filled += rec.holes_filled;
        summary.small_objects_removed += rec.small_objects_removed;
        for w in rec.warnings {
            if !summary.warnings.contains(&w) {
                summary.warnings.push(w);
            }
        }
        for ((key, s), d) in rec.keys.iter().zip(&rec.sizes).zip(&rec.max_dist) {
            *t.sizes.entry(*key).or_default() += s;
            t.n_solid += s;
            let e = t.max_dist.entry(*key).or_insert(0.0);
            *e = e.max(*d);
        }
        for (a, b, v) in rec.saddles {
            let e = t.saddles.entry((a, b)).or_insert(0.0);
            *e = e.max(v);
        }
        t.border.extend(rec.border);
        for (a, b, v) in rec.contacts {
            let e = t.contacts.entry((a, b)).or_default();
            for ax in 0..3 {
                e[ax] += v[ax];
            }
        }
        t.chunk_keys.push(rec.keys);
    }
    progress("labels", cs.len(), cs.len());
    Ok((t, r_max, resumed, clock.timings))
}
