//! `grainbreak segment` chunk by chunk (issue 19): a Zarr volume larger than the memory limit
//! is read box by box and its labels written box by box to a Zarr folder;
//! `grainbreak_segment::chunked` holds the algorithm and why it equals the in-memory one.

use anyhow::{bail, Context, Result};
use grainbreak_segment::chunked::{
    segment_chunked, BlockSource, ChunkOptions, ChunkedSummary, LabelStore, SliceSource, VecStore,
};
use grainbreak_segment::pipeline::SegmentParams;
use grainbreak_volume::io::zarr::CHUNK;
use grainbreak_volume::io::zarr_box::{ZarrBoxReader, ZarrBoxWriter};
use grainbreak_volume::{units, AnyVolume, DType, Volume};
use std::path::Path;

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

struct ZarrStore(ZarrBoxWriter);

impl LabelStore for ZarrStore {
    fn write_box(&mut self, lo: [usize; 3], hi: [usize; 3], data: &[u32]) -> Result<(), String> {
        self.0.write_box(lo, hi, data).map_err(|e| e.to_string())
    }
    fn read_box(&mut self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u32>, String> {
        self.0.read_box(lo, hi).map_err(|e| e.to_string())
    }
    fn begin(&mut self, core: [usize; 3]) -> Result<(), String> {
        self.0.reset(store_chunk(core)).map_err(|e| e.to_string())
    }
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
    let mut store = ZarrStore(ZarrBoxWriter::create(out, shape, spacing, CHUNK)?);
    let pb = super::common::progress(1, "chunks", quiet);
    let cb = progress_cb(&pb);
    let g = ZarrGrey(&r);
    let o = options(c);
    let s = match r.dtype {
        DType::U8 => segment_chunked::<u8>(&g, spacing, p, &o, &mut store, &cb),
        DType::U16 => segment_chunked::<u16>(&g, spacing, p, &o, &mut store, &cb),
        DType::U32 => segment_chunked::<u32>(&g, spacing, p, &o, &mut store, &cb),
        DType::F32 => segment_chunked::<f32>(&g, spacing, p, &o, &mut store, &cb),
    }?;
    pb.finish_and_clear();
    store
        .0
        .finish()
        .with_context(|| format!("writing {}", out.display()))?;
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
