//! How the volume is cut into cores and halo boxes within the memory limit.

use super::{bytes_per_voxel, ChunkOptions, ChunkPlan, BUDGET_FRACTION};
use crate::error::{Result, SegmentError};
use crate::grid::Shape;

/// Cut `shape` into cores so that one core with its halo fits the budget.
pub fn plan(
    shape: Shape,
    grey_bytes: usize,
    halo: usize,
    opts: &ChunkOptions,
) -> Result<ChunkPlan> {
    let bpv = bytes_per_voxel(grey_bytes);
    let budget = (opts.memory_limit as f64 * BUDGET_FRACTION) as u64;
    let ext = |c: [usize; 3]| -> u64 {
        (0..3)
            .map(|k| (c[k] + 2 * halo).min(shape[k]) as u64)
            .product::<u64>()
    };
    let core = match opts.core {
        Some(c) => {
            if c.contains(&0) {
                return Err(SegmentError::InvalidParameter {
                    name: "chunk core",
                    reason: format!("{c:?}: every edge must be >= 1 voxel"),
                });
            }
            std::array::from_fn(|k| c[k].min(shape[k]))
        }
        None => {
            // Candidates: multiples of the alignment (or the whole axis), at most 48 per axis;
            // the best is the one with the largest core share of its halo box, then the
            // largest core. Where no aligned core fits, the alignment is halved.
            let mut level = 0;
            loop {
                let align: [usize; 3] = std::array::from_fn(|k| (opts.align[k] >> level).max(1));
                if let Some(c) = best_core(shape, align, budget, bpv, &ext) {
                    break c;
                }
                if align == [1, 1, 1] {
                    let need = ext([1, 1, 1]) * bpv;
                    return Err(SegmentError::InvalidParameter {
                        name: "memory limit",
                        reason: format!(
                            "{} bytes cannot hold one chunk with a halo of {halo} voxels \
                             ({need} bytes at {bpv} bytes/voxel for the smallest, within {:.0} % \
                             of the limit): raise --memory-limit",
                            opts.memory_limit,
                            BUDGET_FRACTION * 100.0
                        ),
                    });
                }
                level += 1;
            }
        }
    };
    Ok(ChunkPlan {
        core,
        halo,
        grid: std::array::from_fn(|k| shape[k].div_ceil(core[k])),
        chunk_bytes: ext(core) * bpv,
    })
}

pub(super) fn best_core(
    shape: Shape,
    align: [usize; 3],
    budget: u64,
    bpv: u64,
    ext: &dyn Fn([usize; 3]) -> u64,
) -> Option<[usize; 3]> {
    let cands = |k: usize| -> Vec<usize> {
        let a = align[k];
        let m = shape[k].div_ceil(a);
        let step = m.div_ceil(48).max(1);
        let mut v: Vec<usize> = (1..=m)
            .filter(|i| (i - 1) % step == 0 || *i == m)
            .map(|i| (i * a).min(shape[k]))
            .collect();
        v.dedup();
        v
    };
    let mut best: Option<([usize; 3], f64, u64)> = None;
    for &cz in &cands(0) {
        for &cy in &cands(1) {
            for &cx in &cands(2) {
                let c = [cz, cy, cx];
                let e = ext(c);
                if e * bpv > budget {
                    continue;
                }
                let vol = (cz * cy * cx) as u64;
                let eff = vol as f64 / e as f64;
                let better = match best {
                    None => true,
                    Some((_, be, bv)) => eff > be + 1e-9 || (eff > be - 1e-9 && vol > bv),
                };
                if better {
                    best = Some((c, eff, vol));
                }
            }
        }
    }
    best.map(|b| b.0)
}

/// One core box and its halo box, half-open.
#[derive(Clone, Copy, Debug)]
pub(super) struct Chunk {
    pub(super) lo: [usize; 3],
    pub(super) hi: [usize; 3],
    pub(super) elo: [usize; 3],
    pub(super) ehi: [usize; 3],
}

pub(super) fn chunks(shape: Shape, core: [usize; 3], halo: usize) -> Vec<Chunk> {
    let mut out = Vec::new();
    for z in (0..shape[0]).step_by(core[0]) {
        for y in (0..shape[1]).step_by(core[1]) {
            for x in (0..shape[2]).step_by(core[2]) {
                let lo = [z, y, x];
                let hi: [usize; 3] = std::array::from_fn(|k| (lo[k] + core[k]).min(shape[k]));
                out.push(Chunk {
                    lo,
                    hi,
                    elo: std::array::from_fn(|k| lo[k].saturating_sub(halo)),
                    ehi: std::array::from_fn(|k| (hi[k] + halo).min(shape[k])),
                });
            }
        }
    }
    out
}

pub(super) fn box_shape(lo: [usize; 3], hi: [usize; 3]) -> Shape {
    std::array::from_fn(|k| hi[k] - lo[k])
}
