//! `grainbreak segment` chunk by chunk (issue 19): a Zarr volume larger than the memory limit
//! is read box by box and its labels written box by box to a Zarr folder;
//! `grainbreak_segment::chunked` holds the algorithm and why it equals the in-memory one.

use anyhow::{bail, Context, Result};
use grainbreak_segment::chunked::{
    segment_chunked, BlockSource, ChunkOptions, ChunkedSummary, LabelStore, SliceSource, VecStore,
};
use grainbreak_segment::pipeline::SegmentParams;
use grainbreak_volume::atomic::write_atomic_bytes;
use grainbreak_volume::io::zarr::CHUNK;
use grainbreak_volume::io::zarr_box::{ZarrBoxReader, ZarrBoxWriter};
use grainbreak_volume::{units, AnyVolume, DType, Volume};
use std::path::{Path, PathBuf};

/// A Zarr grey volume as the chunked pipeline's source, in one stored type.
struct ZarrGrey<'a>(&'a ZarrBoxReader);

macro_rules! zarr_source {
    ($t:ty, $read:ident) => {
        impl BlockSource<$t> for ZarrGrey<'_> {
            fn shape(&self) -> [usize; 3] {
                self.0.shape
            }
            fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<$t>, String> {
                self.0.$read(lo, hi).map_err(|e| e.to_string())
            }
        }
    };
}
zarr_source!(u8, read_box_u8);
zarr_source!(u16, read_box_u16);
zarr_source!(u32, read_box_u32);
zarr_source!(f32, read_box_f32);

/// The labels under construction (the writer's partial folder) and the records that let an
/// interrupted run resume, one file each in `journal` (written atomically, after the labels
/// they describe).
struct ZarrStore {
    w: ZarrBoxWriter,
    journal: PathBuf,
    /// Chunk records saved by this run or found from an earlier one: work worth keeping.
    chunks_kept: usize,
}

impl LabelStore for ZarrStore {
    fn write_box(&mut self, lo: [usize; 3], hi: [usize; 3], data: &[u32]) -> Result<(), String> {
        self.w.write_box(lo, hi, data).map_err(|e| e.to_string())
    }
    fn read_box(&mut self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u32>, String> {
        self.w.read_box(lo, hi).map_err(|e| e.to_string())
    }
    fn begin(&mut self, core: [usize; 3]) -> Result<(), String> {
        self.w.reset(store_chunk(core)).map_err(|e| e.to_string())
    }
    fn load_record(&mut self, name: &str) -> Result<Option<String>, String> {
        match std::fs::read_to_string(self.journal.join(name)) {
            Ok(t) => {
                if name.starts_with("labels-") {
                    self.chunks_kept += 1;
                }
                Ok(Some(t))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("{}: {e}", self.journal.join(name).display())),
        }
    }
    fn save_record(&mut self, name: &str, text: &str) -> Result<(), String> {
        if name.starts_with("labels-") {
            self.chunks_kept += 1;
        }
        write_atomic_bytes(&self.journal.join(name), text.as_bytes()).map_err(|e| e.to_string())
    }
}

/// What the records of an interrupted run must have been made from: the input (its path,
/// metadata, and the number, sizes and latest modification of its files) and the output's
/// shape and voxel size (the caller adds the parameters).
fn input_fingerprint(input: &Path, shape: [usize; 3], spacing: [f64; 3]) -> Result<String> {
    let canon = input
        .canonicalize()
        .with_context(|| format!("reading {}", input.display()))?;
    let (mut files, mut bytes, mut newest) = (0u64, 0u64, 0u128);
    let mut stack = vec![canon.clone()];
    let mut meta = String::new();
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("reading {}", d.display()))? {
            let e = e?;
            let m = e.metadata()?;
            if m.is_dir() {
                stack.push(e.path());
            } else {
                files += 1;
                bytes += m.len();
                if let Ok(t) = m.modified() {
                    let ns = t
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, |d| d.as_nanos());
                    newest = newest.max(ns);
                }
                if e.file_name() == "zarr.json" {
                    meta.push_str(&std::fs::read_to_string(e.path()).unwrap_or_default());
                }
            }
        }
    }
    Ok(format!(
        "{}\n{files} files, {bytes} bytes, newest {newest} ns\n{shape:?} {spacing:?}\n{meta}",
        canon.display()
    ))
}

/// The folder of records next to the output `out`.
pub fn journal_path(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "labels.zarr".into());
    out.with_file_name(format!(".{name}.resume"))
}

/// Stored chunk shape for cores of `core` voxels: per axis the largest divisor of the core
/// edge within the usual chunk edge (so that a core is whole stored chunks) — unless that
/// divisor is small (a prime core edge), where the usual edge is kept.
fn store_chunk(core: [usize; 3]) -> [usize; 3] {
    std::array::from_fn(|k| {
        let cap = CHUNK[k];
        if core[k] <= cap {
            return core[k];
        }
        let d = (1..=cap).rev().find(|d| core[k] % d == 0).unwrap_or(1);
        if d * 4 >= cap {
            d
        } else {
            cap
        }
    })
}

/// Chunking options from the command line.
pub struct Chunking {
    pub halo: Option<usize>,
    pub core: Option<[usize; 3]>,
}

/// Bytes the in-memory pipeline needs for a volume of `voxels` of `grey_bytes` each (the
/// grey volume, its denoised copy, then about 10 bytes/voxel; crate README of
/// grainbreak-segment).
pub fn in_memory_bytes(voxels: u128, grey_bytes: usize) -> u128 {
    voxels * (2 * grey_bytes as u128 + 10)
}

fn options(c: &Chunking) -> ChunkOptions {
    ChunkOptions {
        memory_limit: grainbreak_volume::budget::memory_limit(),
        halo: c.halo,
        core: c.core,
        align: CHUNK,
    }
}

fn progress_cb(pb: &indicatif::ProgressBar) -> impl Fn(&str, usize, usize) + Sync + '_ {
    move |pass: &str, done: usize, total: usize| {
        pb.set_message(pass.to_string());
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    }
}

/// Segment the Zarr volume at `input` into the Zarr folder `out`; returns the summary, the
/// shape and the voxel size used.
pub fn run_zarr(
    input: &Path,
    out: &Path,
    voxel_size: Option<&str>,
    p: &SegmentParams,
    c: &Chunking,
    quiet: bool,
) -> Result<(ChunkedSummary, [usize; 3], [f64; 3])> {
    let r = ZarrBoxReader::open(input)?;
    let shape = r.shape;
    let spacing = match voxel_size {
        Some(s) => units::parse_voxel_size(s)?,
        None => r.spacing_m.unwrap_or_else(|| {
            eprintln!(
                "warning: {} carries no voxel size; using 1 m per voxel. Pass --voxel-size (e.g. 20um) for physical results.",
                input.display()
            );
            [1.0; 3]
        }),
    };
    // An interrupted run on the same input (and, the library checks, the same parameters)
    // left its labels and records next to the output: go on from them.
    let journal = journal_path(out);
    let fp = format!(
        "{}\n{p:?}\n{:?} {:?} {}",
        input_fingerprint(input, shape, spacing)?,
        c.halo,
        c.core,
        env!("CARGO_PKG_VERSION")
    );
    let fp_file = journal.join("input");
    let same_input = std::fs::read_to_string(&fp_file).is_ok_and(|t| t == fp);
    let (w, resumed) = ZarrBoxWriter::create_resumable(out, shape, spacing, CHUNK, same_input)?;
    if !resumed {
        if journal.exists() {
            std::fs::remove_dir_all(&journal)
                .with_context(|| format!("removing {}", journal.display()))?;
        }
        std::fs::create_dir_all(&journal)
            .with_context(|| format!("creating {}", journal.display()))?;
        write_atomic_bytes(&fp_file, fp.as_bytes())?;
    } else {
        // On stderr also with --json: a resumed run should never pass unnoticed.
        eprintln!(
            "resuming the interrupted run whose work is kept in {} and {}",
            grainbreak_volume::io::zarr_box::partial_path(out).display(),
            journal.display()
        );
    }
    let mut store = ZarrStore {
        w,
        journal: journal.clone(),
        chunks_kept: 0,
    };
    let pb = super::common::progress(1, "chunks", quiet);
    let cb = progress_cb(&pb);
    let g = ZarrGrey(&r);
    let o = options(c);
    let s = match r.dtype {
        DType::U8 => segment_chunked::<u8>(&g, spacing, p, &o, &mut store, &cb),
        DType::U16 => segment_chunked::<u16>(&g, spacing, p, &o, &mut store, &cb),
        DType::U32 => segment_chunked::<u32>(&g, spacing, p, &o, &mut store, &cb),
        DType::F32 => segment_chunked::<f32>(&g, spacing, p, &o, &mut store, &cb),
    };
    pb.finish_and_clear();
    let s = match s {
        Ok(s) => s,
        Err(e) if store.chunks_kept > 0 => {
            return Err(anyhow::Error::new(e).context(format!(
                "segmenting {} chunk by chunk (the chunks done are kept in {} and {}: run the \
                 same command again to resume)",
                input.display(),
                grainbreak_volume::io::zarr_box::partial_path(out).display(),
                journal.display()
            )))
        }
        Err(e) => {
            store.w.keep_partial(false);
            drop(store);
            let _ = std::fs::remove_dir_all(&journal);
            return Err(e.into());
        }
    };
    store
        .w
        .finish()
        .with_context(|| format!("writing {}", out.display()))?;
    // The output is complete: its records have served.
    std::fs::remove_dir_all(&journal).with_context(|| format!("removing {}", journal.display()))?;
    Ok((s, shape, spacing))
}

/// Segment a volume already in memory chunk by chunk (`--chunked` on a volume that fits:
/// the check of the chunked path against the in-memory one).
pub fn run_in_memory(
    vol: &AnyVolume,
    p: &SegmentParams,
    c: &Chunking,
    quiet: bool,
) -> Result<(ChunkedSummary, Volume<u32>)> {
    let shape = vol.shape();
    let spacing = vol.spacing_m();
    let mut store = VecStore::new(shape);
    let pb = super::common::progress(1, "chunks", quiet);
    let cb = progress_cb(&pb);
    let o = options(c);
    let s = match vol {
        AnyVolume::U8(v) => segment_chunked(
            &SliceSource {
                data: v.data(),
                shape,
            },
            spacing,
            p,
            &o,
            &mut store,
            &cb,
        ),
        AnyVolume::U16(v) => segment_chunked(
            &SliceSource {
                data: v.data(),
                shape,
            },
            spacing,
            p,
            &o,
            &mut store,
            &cb,
        ),
        AnyVolume::U32(v) => segment_chunked(
            &SliceSource {
                data: v.data(),
                shape,
            },
            spacing,
            p,
            &o,
            &mut store,
            &cb,
        ),
        AnyVolume::F32(v) => segment_chunked(
            &SliceSource {
                data: v.data(),
                shape,
            },
            spacing,
            p,
            &o,
            &mut store,
            &cb,
        ),
    }?;
    pb.finish_and_clear();
    let out = Volume::new(shape, spacing, store.labels)?.with_origin(vol.origin_m());
    Ok((s, out))
}

/// `--chunk ZxYxX`.
pub fn parse_core(s: &str) -> Result<[usize; 3]> {
    let v = units::parse_shape(s).with_context(|| format!("--chunk `{s}`: give ZxYxX voxels"))?;
    if v.contains(&0) {
        bail!("--chunk `{s}`: every edge must be >= 1 voxel");
    }
    Ok(v)
}
