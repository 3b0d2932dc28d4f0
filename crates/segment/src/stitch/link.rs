//! The linking stages of the stitcher (see the module docs of [`crate::stitch`]).

use super::slices::{iou, overlap_fraction, pair_table, sections, Overlap, Sections};
use crate::error::{Result, SegmentError};
use crate::grid::{check_shape, Shape};
use grainbreak_volume::union_find::{find, union};
use rayon::prelude::*;
use std::collections::HashMap;

/// Which number a candidate link must reach to be accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum LinkWeight {
    /// shared / union (Cellpose's stitch3D rule). Rejects a grain's small polar section
    /// against the larger next one, so caps become separate objects.
    Iou,
    /// shared / area of the smaller section (micro-sam's overlap rule). Accepts polar sections.
    #[serde(rename = "overlap")]
    #[cfg_attr(feature = "clap", value(name = "overlap"))]
    OverlapFraction,
}

/// Parameters of [`stitch`].
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct StitchOptions {
    /// Weight used for the acceptance threshold (the greedy order is always by IoU).
    pub weight: LinkWeight,
    /// Minimum link weight, in (0, 1].
    pub min_overlap: f64,
    /// Missing slices bridged by gap closing (0 = none). At most 8.
    pub max_gap: usize,
    /// Draw the sections of closed gaps (intersection of the two ends, unlabelled pixels only).
    pub fill_gaps: bool,
    /// Piece attachment threshold on the piece's own area; `None` disables it.
    pub attach_fraction: Option<f64>,
    /// A piece is attached only if its volume is at most this fraction of the grain it joins
    /// (a lobe or branch of a non-convex grain is a small part of it; a grain resting on
    /// another under its overhang is not). 1 or more attaches regardless of size.
    pub attach_max_volume_ratio: f64,
    /// A piece is attached only if its section at the junction is at least this fraction of
    /// its own largest section: a lobe or branch meets its grain at full width, while a
    /// separate convex grain under another's overhang meets it with its narrowing cap (the
    /// reasoning of the valley cut, applied across the junction). `None` disables the test.
    pub attach_cap_ratio: Option<f64>,
    /// Minimum z-extent of a kept grain, in slices (1 keeps everything).
    pub min_z: usize,
    /// Minimum z-extent of a grain that reaches the first or last slice (1 keeps them all):
    /// the end of the scan cuts grains to any thickness, so one slice there is a real grain
    /// more often than a spurious mask (on the dense gen2 phantom 23 of its 27 one-slice
    /// grains lie in an end slice).
    pub min_z_ends: usize,
    /// Valley cut: a track is cut where its section area falls below this fraction of the
    /// largest area on both sides (two grains stacked in z meet cap to cap; a convex grain's
    /// area rises and falls once). `None` disables it.
    pub valley_ratio: Option<f64>,
}

impl Default for StitchOptions {
    /// Defaults chosen on the dense phantom (see `tests/stitch.rs` and the report in the
    /// issue): overlap fraction 0.5 links polar sections, gaps of up to 2 slices are closed.
    fn default() -> Self {
        Self {
            weight: LinkWeight::OverlapFraction,
            min_overlap: 0.5,
            max_gap: 2,
            fill_gaps: true,
            attach_fraction: Some(0.7),
            attach_max_volume_ratio: 0.1,
            attach_cap_ratio: Some(0.5),
            min_z: 2,
            min_z_ends: 1,
            valley_ratio: Some(0.5),
        }
    }
}

/// What the stitcher did; serialises to the JSON of `grainbreak stitch`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StitchReport {
    /// Grains in the output.
    pub n_grains: u64,
    /// 2D sections in the input (all slices).
    pub n_sections: u64,
    /// Accepted links between neighbouring slices (after bridge cuts).
    pub links: u64,
    /// Sections detached from both neighbours because their links chained a section of z-1 to
    /// one of z+1 that it does not overlap (a mask bridging two grains).
    pub bridge_cuts: u64,
    /// Gaps of missing slices closed.
    pub gaps_closed: u64,
    /// Pixels drawn into closed gaps.
    pub gap_pixels_filled: u64,
    /// Track pieces attached to a neighbouring grain.
    pub pieces_attached: u64,
    /// Tracks cut at an area valley (two grains meeting cap to cap).
    pub valley_cuts: u64,
    /// Tracks dropped for spanning fewer than `min_z` slices.
    pub objects_dropped: u64,
    /// Voxels of the dropped tracks.
    pub voxels_dropped: u64,
    /// Sections per input slice.
    pub sections_per_slice: Vec<u64>,
    /// Grains present in each output slice.
    pub grains_per_slice: Vec<u64>,
}

/// Greedy one-to-one acceptance of candidate links: by decreasing IoU, ties by (a, b).
/// Returns the accepted pairs.
fn greedy(
    cands: &[Overlap],
    s: &Sections,
    o: &StitchOptions,
    succ: &mut [Option<usize>],
    pred: &mut [Option<usize>],
) -> Vec<(usize, usize)> {
    let mut c: Vec<(f64, &Overlap)> = cands
        .iter()
        .filter(|e| succ[e.a].is_none() && pred[e.b].is_none())
        .map(|e| (iou(s.area[e.a], s.area[e.b], e.pixels), e))
        .collect();
    c.sort_by(|x, y| {
        y.0.total_cmp(&x.0)
            .then((x.1.a, x.1.b).cmp(&(y.1.a, y.1.b)))
    });
    let mut acc = Vec::new();
    for (w_iou, e) in c {
        let w = match o.weight {
            LinkWeight::Iou => w_iou,
            LinkWeight::OverlapFraction => overlap_fraction(s.area[e.a], s.area[e.b], e.pixels),
        };
        if w >= o.min_overlap && succ[e.a].is_none() && pred[e.b].is_none() {
            succ[e.a] = Some(e.b);
            pred[e.b] = Some(e.a);
            acc.push((e.a, e.b));
        }
    }
    acc
}

/// Cut every track at its deep area valleys: a section whose area is below `ratio` times the
/// largest area before it and the largest after it on the same track. The link cut is the one
/// beside the valley section with the smaller IoU (where the two grains' caps meet). Repeats
/// on the pieces until no valley is left. Returns the number of cuts.
fn valley_cuts(
    s: &Sections,
    shared: &HashMap<(usize, usize), u64>,
    ratio: f64,
    succ: &mut [Option<usize>],
    pred: &mut [Option<usize>],
) -> u64 {
    let mut cuts = 0;
    let mut stack: Vec<usize> = (0..succ.len()).filter(|&g| pred[g].is_none()).collect();
    // Work on tracks by their first section; a cut pushes the second piece's start.
    while let Some(start) = stack.pop() {
        let mut track = vec![start];
        while let Some(n) = succ[*track.last().expect("non-empty")] {
            track.push(n);
        }
        if track.len() < 3 {
            continue;
        }
        let area: Vec<f64> = track.iter().map(|&g| s.area[g] as f64).collect();
        let n = area.len();
        let mut left = vec![0.0f64; n];
        let mut right = vec![0.0f64; n];
        for i in 1..n {
            left[i] = left[i - 1].max(area[i - 1]);
        }
        for i in (0..n - 1).rev() {
            right[i] = right[i + 1].max(area[i + 1]);
        }
        // The deepest valley first (relative to the smaller side), ties by position.
        let deepest = (1..n - 1)
            .filter(|&i| area[i] < ratio * left[i].min(right[i]))
            .min_by(|&i, &j| {
                (area[i] / left[i].min(right[i]))
                    .total_cmp(&(area[j] / left[j].min(right[j])))
                    .then(i.cmp(&j))
            });
        let Some(i) = deepest else { continue };
        let link_iou = |a: usize, b: usize| {
            iou(
                s.area[a],
                s.area[b],
                shared.get(&(a, b)).copied().unwrap_or(0),
            )
        };
        let (a, b) = if link_iou(track[i - 1], track[i]) <= link_iou(track[i], track[i + 1]) {
            (track[i - 1], track[i])
        } else {
            (track[i], track[i + 1])
        };
        succ[a] = None;
        pred[b] = None;
        cuts += 1;
        stack.push(start);
        stack.push(b);
    }
    cuts
}

fn check(o: &StitchOptions) -> Result<()> {
    let bad = |name, reason: String| Err(SegmentError::InvalidParameter { name, reason });
    if !(o.min_overlap.is_finite() && o.min_overlap > 0.0 && o.min_overlap <= 1.0) {
        return bad(
            "min_overlap",
            format!("{} must be in (0, 1]", o.min_overlap),
        );
    }
    if o.max_gap > 8 {
        return bad(
            "max_gap",
            format!(
                "{} missing slices is not a gap but a hole in the data; use at most 8",
                o.max_gap
            ),
        );
    }
    if let Some(a) = o.attach_fraction {
        if !(a.is_finite() && a > 0.0 && a <= 1.0) {
            return bad("attach_fraction", format!("{a} must be in (0, 1]"));
        }
    }
    if let Some(v) = o.valley_ratio {
        if !(v.is_finite() && v > 0.0 && v < 1.0) {
            return bad("valley_ratio", format!("{v} must be in (0, 1)"));
        }
    }
    if let Some(v) = o.attach_cap_ratio {
        if !(v.is_finite() && v > 0.0 && v <= 1.0) {
            return bad("attach_cap_ratio", format!("{v} must be in (0, 1]"));
        }
    }
    if !(o.attach_max_volume_ratio.is_finite() && o.attach_max_volume_ratio > 0.0) {
        return bad(
            "attach_max_volume_ratio",
            format!("{} must be positive", o.attach_max_volume_ratio),
        );
    }
    if o.min_z == 0 {
        return bad("min_z", "must be >= 1 slice".into());
    }
    if o.min_z_ends == 0 {
        return bad("min_z_ends", "must be >= 1 slice".into());
    }
    Ok(())
}

/// Stitches a stack of independently labelled z-slices (`labels`, C order, `shape` =
/// [nz, ny, nx], 0 = background, any numbering per slice) into 3D grains. Returns the 3D label
/// volume (grains 1..=n) and a report. See [`crate::stitch`] for the algorithm and its
/// references. Deterministic for any thread count.
pub fn stitch(labels: &[u32], shape: Shape, o: &StitchOptions) -> Result<(Vec<u32>, StitchReport)> {
    check_shape(labels.len(), shape)?;
    check(o)?;
    let nz = shape[0];
    let plane = shape[1] * shape[2];
    let s = sections(labels, shape)?;
    let ns = s.area.len();
    let mut rep = StitchReport {
        n_sections: ns as u64,
        sections_per_slice: (0..nz).map(|z| s.count(z) as u64).collect(),
        ..Default::default()
    };

    // Tables for neighbouring slices (d = 1) and for the gaps (d = 2..=max_gap+1; d = 2 also
    // serves the bridge test), computed in parallel, collected in slice order.
    let dmax = (o.max_gap + 1).max(2);
    let tables: Vec<Vec<Vec<Overlap>>> = (1..=dmax)
        .map(|d| {
            (0..nz.saturating_sub(d))
                .into_par_iter()
                .map(|z| pair_table(&s, shape, z, z + d))
                .collect()
        })
        .collect();

    let mut succ = vec![None; ns];
    let mut pred = vec![None; ns];
    for t in &tables[0] {
        greedy(t, &s, o, &mut succ, &mut pred);
    }

    // Bridge cuts.
    let skip: HashMap<(usize, usize), u64> = tables[1]
        .iter()
        .flatten()
        .map(|e| ((e.a, e.b), e.pixels))
        .collect();
    let mut adj: HashMap<(usize, usize), u64> = tables[0]
        .iter()
        .flatten()
        .map(|e| ((e.a, e.b), e.pixels))
        .collect();
    for m in 0..ns {
        if let (Some(p), Some(q)) = (pred[m], succ[m]) {
            let shared = skip.get(&(p, q)).cloned().unwrap_or(0);
            if overlap_fraction(s.area[p], s.area[q], shared) < 0.5 {
                // Detach the bridge from both sides: gap closing then reconnects each grain
                // around it, and the bridge itself is left to min_z / the 3D refinement,
                // which splits its pixels between the grains at the distance-map saddle.
                succ[p] = None;
                pred[m] = None;
                succ[m] = None;
                pred[q] = None;
                rep.bridge_cuts += 1;
            }
        }
    }
    rep.links = succ.iter().filter(|v| v.is_some()).count() as u64;

    // Gap closing, smaller gaps first.
    let mut gap_links: Vec<(usize, usize)> = Vec::new();
    for d in 2..=o.max_gap + 1 {
        for t in &tables[d - 1] {
            gap_links.extend(greedy(t, &s, o, &mut succ, &mut pred));
        }
    }
    rep.gaps_closed = gap_links.len() as u64;

    if let Some(v) = o.valley_ratio {
        let shared: HashMap<(usize, usize), u64> = tables
            .iter()
            .flatten()
            .flatten()
            .map(|e| ((e.a, e.b), e.pixels))
            .collect();
        rep.valley_cuts = valley_cuts(&s, &shared, v, &mut succ, &mut pred);
        gap_links.retain(|&(a, b)| succ[a] == Some(b));
    }

    let mut parent: Vec<usize> = (0..ns).collect();
    for (a, b) in succ.iter().enumerate() {
        if let Some(b) = *b {
            union(&mut parent, a, b);
        }
    }

    // Piece attachment: only sections still without predecessor / successor.
    if let Some(af) = o.attach_fraction {
        for e in tables[0].iter().flatten() {
            adj.entry((e.a, e.b)).or_insert(e.pixels);
        }
        // Best partner of each start in the slice below / each end in the slice above,
        // by shared pixels then index.
        let mut best_below: Vec<Option<(u64, usize)>> = vec![None; ns];
        let mut best_above: Vec<Option<(u64, usize)>> = vec![None; ns];
        for e in tables[0].iter().flatten() {
            if pred[e.b].is_none()
                && best_below[e.b].is_none_or(|(c, a)| {
                    (e.pixels, std::cmp::Reverse(e.a)) > (c, std::cmp::Reverse(a))
                })
            {
                best_below[e.b] = Some((e.pixels, e.a));
            }
            if succ[e.a].is_none()
                && best_above[e.a].is_none_or(|(c, b)| {
                    (e.pixels, std::cmp::Reverse(e.b)) > (c, std::cmp::Reverse(b))
                })
            {
                best_above[e.a] = Some((e.pixels, e.b));
            }
        }
        // Track volumes (pixels), kept per root as pieces join.
        // Largest section of each track, fixed before any piece joins: the cap test compares
        // a junction section with its own track, not with what was attached to it.
        let mut vol = vec![0u64; ns];
        let mut amax = vec![0u64; ns];
        for g in 0..ns {
            let r = find(&mut parent, g);
            vol[r] += s.area[g];
            amax[r] = amax[r].max(s.area[g]);
        }
        let track_max: Vec<u64> = (0..ns).map(|g| amax[find(&mut parent, g)]).collect();
        // Each track joins at most one grain, through the junction that shares the most
        // pixels: a one-slice piece lies inside a section of both neighbouring slices, and a
        // track has two ends, so attaching at every valid junction would bridge two grains.
        let track_of: Vec<usize> = (0..ns).map(|g| find(&mut parent, g)).collect();
        let mut joined = vec![false; ns];
        for g in 0..ns {
            if joined[track_of[g]] {
                continue;
            }
            let mut best: Option<(u64, usize)> = None;
            for (c, other) in [best_below[g], best_above[g]].into_iter().flatten() {
                let (rg, ro) = (find(&mut parent, g), find(&mut parent, other));
                if rg == ro || (c as f64) < af * s.area[g] as f64 {
                    continue;
                }
                if vol[rg] as f64 > o.attach_max_volume_ratio * vol[ro] as f64 {
                    continue;
                }
                if let Some(cr) = o.attach_cap_ratio {
                    if (s.area[g] as f64) < cr * track_max[g] as f64 {
                        continue;
                    }
                }
                if best.is_none_or(|(bc, _)| c > bc) {
                    best = Some((c, other));
                }
            }
            if let Some((_, other)) = best {
                let (rg, ro) = (find(&mut parent, g), find(&mut parent, other));
                let total = vol[rg] + vol[ro];
                union(&mut parent, g, other);
                vol[find(&mut parent, g)] = total;
                joined[track_of[g]] = true;
                rep.pieces_attached += 1;
            }
        }
    }

    // Tracks: z-extent, then numbering by first section.
    let roots: Vec<usize> = (0..ns).map(|g| find(&mut parent, g)).collect();
    let mut zmin = vec![usize::MAX; ns];
    let mut zmax = vec![0usize; ns];
    for z in 0..nz {
        for &r in &roots[s.offset[z]..s.offset[z + 1]] {
            zmin[r] = zmin[r].min(z);
            zmax[r] = zmax[r].max(z);
        }
    }
    let mut id = vec![0u32; ns];
    let mut n = 0u32;
    for g in 0..ns {
        if roots[g] == g {
            let at_end = zmin[g] == 0 || zmax[g] + 1 == nz;
            let need = if at_end { o.min_z_ends } else { o.min_z };
            if zmax[g] + 1 - zmin[g] >= need {
                n += 1;
                id[g] = n;
            } else {
                rep.objects_dropped += 1;
            }
        }
    }
    let sec_id: Vec<u32> = (0..ns).map(|g| id[roots[g]]).collect();
    rep.voxels_dropped = sec_id
        .iter()
        .zip(&s.area)
        .filter(|(&l, _)| l == 0)
        .map(|(_, &a)| a)
        .sum();

    let mut out: Vec<u32> = vec![0u32; labels.len()];
    out.par_chunks_mut(plane).enumerate().for_each(|(z, o)| {
        let loc = &s.local[z * plane..(z + 1) * plane];
        for (v, &k) in o.iter_mut().zip(loc) {
            if k != 0 {
                *v = sec_id[s.global(z, k)];
            }
        }
    });
    if o.fill_gaps {
        for &(a, b) in &gap_links {
            let (za, zb) = (s.slice_of(a), s.slice_of(b));
            let (ka, kb) = ((a - s.offset[za] + 1) as u32, (b - s.offset[zb] + 1) as u32);
            let l = sec_id[a];
            if l == 0 {
                continue;
            }
            for p in 0..plane {
                if s.local[za * plane + p] == ka && s.local[zb * plane + p] == kb {
                    for z in za + 1..zb {
                        if labels[z * plane + p] == 0 && out[z * plane + p] == 0 {
                            out[z * plane + p] = l;
                            rep.gap_pixels_filled += 1;
                        }
                    }
                }
            }
        }
    }
    rep.n_grains = n as u64;
    rep.grains_per_slice = out
        .par_chunks(plane)
        .map(|sl| {
            let mut v: Vec<u32> = sl.iter().cloned().filter(|&x| x != 0).collect();
            v.sort_unstable();
            v.dedup();
            v.len() as u64
        })
        .collect();
    Ok((out, rep))
}
