//! Crushing one grain of a study and describing its fragments: the per-grain job the runner
//! runs in parallel. Each job is a plain function of the grain's mesh and the parameters.

use crate::config::StudyConfig;
use crate::results::{
    BreakageRendering, CrushOutcome, Curve, FragmentRecord, GrainView, Morphology,
};
use glam::{DQuat, DVec3};
use grainbreak_dem::output::write_outputs;
use grainbreak_dem::run::Crusher;
use grainbreak_dem::Params;
use grainbreak_morph::{box_count, BoxCountOptions, TriMesh};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A crushed grain: outcome, measured fragments, the Fig. 10 rendering (first grain only)
/// and the compact 3D view.
pub type GrainCrush = (
    CrushOutcome,
    Vec<FragmentRecord>,
    Option<BreakageRendering>,
    Option<GrainView>,
);

/// What one grain's job leaves in `grains/label_NNNNN/result.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GrainJobResult {
    /// The grain.
    pub label: u32,
    /// Fingerprint of everything that determines the result; `--resume` redoes a grain whose
    /// fingerprint changed.
    pub fingerprint: String,
    /// The crush outcome.
    pub crush: CrushOutcome,
    /// Its fragments, measured.
    pub fragments: Vec<FragmentRecord>,
    /// The Fig. 10 rendering (first grain only).
    pub rendering: Option<BreakageRendering>,
    /// The compact blocks for the report's 3D view (absent in results of older versions).
    #[serde(default)]
    pub view: Option<GrainView>,
}

fn world_planes(
    shape: &grainbreak_dem::geometry::polyhedron::ConvexPolyhedron,
    x: DVec3,
    q: DQuat,
) -> Vec<(DVec3, f64)> {
    shape
        .faces
        .iter()
        .map(|f| {
            let n = q * f.normal;
            (n, f.offset + n.dot(x))
        })
        .collect()
}

/// Voxelise a union of posed convex blocks at `pitch` (voxel centres inside any block) and
/// box-count it. Exact inside/outside tests on the blocks' planes; no surface meshing needed.
fn fragment_fd(
    c: &Crusher,
    pos: &[DVec3],
    rot: &[DQuat],
    members: &[usize],
    grid: FdGrid,
    bc: &BoxCountOptions,
) -> (f64, f64) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let planes: Vec<Vec<(DVec3, f64)>> = members
        .iter()
        .map(|&b| {
            let blk = &c.model.blocks[b];
            for v in &blk.verts {
                let w = pos[b] + rot[b] * *v;
                lo = lo.min(w);
                hi = hi.max(w);
            }
            world_planes(&blk.shape, pos[b], rot[b])
        })
        .collect();
    let pitch = grid.pitch_for((hi - lo).max_element());
    if !(pitch > 0.0) {
        return (f64::NAN, f64::NAN);
    }
    let n = ((hi - lo) / pitch).ceil().max(DVec3::ONE);
    let shape = [n.z as usize + 1, n.y as usize + 1, n.x as usize + 1];
    if shape.iter().product::<usize>() > 64_000_000 {
        return (f64::NAN, f64::NAN);
    }
    let mut mask = vec![0u8; shape.iter().product()];
    for pl in &planes {
        for z in 0..shape[0] {
            for y in 0..shape[1] {
                for x in 0..shape[2] {
                    let p = lo + DVec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * pitch;
                    if pl.iter().all(|(nn, d)| nn.dot(p) <= *d) {
                        mask[(z * shape[1] + y) * shape[2] + x] = 1;
                    }
                }
            }
        }
    }
    match box_count(&mask, shape, bc) {
        Ok(r) => (r.fd, r.r2),
        Err(_) => (f64::NAN, f64::NAN),
    }
}

fn block_faces(c: &Crusher, pos: &[DVec3], rot: &[DQuat]) -> Vec<Vec<Vec<[f64; 3]>>> {
    c.model
        .blocks
        .iter()
        .enumerate()
        .map(|(i, b)| {
            b.shape
                .faces
                .iter()
                .map(|f| {
                    f.verts
                        .iter()
                        .map(|v| (pos[i] + rot[i] * *v).to_array())
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// The compact 3D view of a crushed grain (see [`GrainView`]); None when a block has more than
/// 255 vertices or faces (never for Voronoi blocks, which have tens) or there are more than
/// 65,535 fragments.
pub fn grain_view(c: &Crusher, label: u32, block_fragment: &[usize]) -> Option<GrainView> {
    use base64::Engine;
    let (pos, rot) = c.poses();
    let blocks = &c.model.blocks;
    let (mut nv, mut nf, mut lens, mut loops) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut before, mut after) = (Vec::new(), Vec::new());
    for (i, b) in blocks.iter().enumerate() {
        if b.verts.len() > 255 || b.shape.faces.len() > 255 {
            return None;
        }
        nv.push(b.verts.len() as u8);
        nf.push(b.shape.faces.len() as u8);
        for f in &b.shape.faces {
            lens.push(u8::try_from(f.verts.len()).ok()?);
            for v in &f.verts {
                // The block's distinct vertex nearest to this face vertex (they coincide).
                let k = (0..b.verts.len())
                    .min_by(|&x, &y| {
                        (b.verts[x] - *v)
                            .length_squared()
                            .total_cmp(&(b.verts[y] - *v).length_squared())
                    })
                    .unwrap_or(0);
                loops.push(k as u8);
            }
        }
        for v in &b.verts {
            before.push(b.x0_m + b.q0 * *v);
            after.push(pos[i] + rot[i] * *v);
        }
    }
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in before.iter().chain(&after) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let step = ((hi - lo).max_element() / 65535.0).max(f64::MIN_POSITIVE);
    let quant = |pts: &[DVec3]| -> Vec<u8> {
        pts.iter()
            .flat_map(|p| {
                let q = ((*p - lo) / step)
                    .round()
                    .clamp(DVec3::ZERO, DVec3::splat(65535.0));
                [q.x as u16, q.y as u16, q.z as u16]
            })
            .flat_map(|v| v.to_le_bytes())
            .collect()
    };
    let frag: Vec<u8> = block_fragment
        .iter()
        .map(|&f| u16::try_from(f).ok())
        .collect::<Option<Vec<u16>>>()?
        .into_iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let b64 = |v: &[u8]| base64::engine::general_purpose::STANDARD.encode(v);
    Some(GrainView {
        label,
        n_blocks: blocks.len(),
        origin_m: lo.to_array(),
        step_m: step,
        block_nverts: b64(&nv),
        block_nfaces: b64(&nf),
        loop_lens: b64(&lens),
        loops: b64(&loops),
        before: b64(&quant(&before)),
        after: b64(&quant(&after)),
        fragment: b64(&frag),
    })
}

/// How an object is voxelised for box counting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FdGrid {
    /// One pitch (m) for every object: F_D then also reads the object's size in voxels.
    Pitch(f64),
    /// Each object on its own grid with this many voxels across its largest extent (the
    /// size-normalised F_D of `grainbreak fractal --normalise`).
    VoxelsAcross(usize),
}

impl FdGrid {
    /// The pitch (m) for an object whose largest extent is `extent_m`.
    pub fn pitch_for(self, extent_m: f64) -> f64 {
        match self {
            FdGrid::Pitch(p) => p,
            FdGrid::VoxelsAcross(n) => extent_m / n as f64,
        }
    }
}

/// Crush `mesh` (metres, any pose) with `params`, write the crusher's own outputs into
/// `dir/crush/`, and return the outcome with every fragment measured. `grid` is the
/// voxelisation of the fragments' box counting; `d_eq_strength` puts the grain's
/// volume-equivalent diameter instead of the platen gap in sigma_f = F / d^2.
#[allow(clippy::too_many_arguments)]
pub fn crush_grain(
    label: u32,
    mesh: &TriMesh,
    params: &Params,
    grid: FdGrid,
    bc: &BoxCountOptions,
    render: bool,
    d_eq_strength: bool,
    dir: &Path,
) -> Result<GrainCrush, String> {
    let run = grainbreak_dem::crush(mesh, params, |_| {}).map_err(|e| e.to_string())?;
    let (c, out, wall) = (&run.crusher, &run.outcome, run.wall_s);
    write_outputs(&dir.join("crush"), c, out).map_err(|e| format!("writing crush outputs: {e}"))?;
    let s = &out.summary;
    let force_n: Vec<f64> = c
        .recorder
        .rows
        .iter()
        .map(|r| 0.5 * (r.force_top_n + r.force_bottom_n))
        .collect();
    let peak_index = force_n
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i);
    let curve = Curve {
        displacement_m: c.recorder.rows.iter().map(|r| r.displacement_m).collect(),
        force_n,
        peak_index,
        name: format!("grain {label}"),
    };
    let kinetic_ratio = s.quasi_static.max_kinetic_strain_ratio;
    let outcome = CrushOutcome {
        peak_force_n: s.peak_force_n,
        d_strength_m: if d_eq_strength {
            s.d_eq_m
        } else {
            s.d_platen_m
        },
        sigma_f_pa: if d_eq_strength {
            s.peak_force_n / (s.d_eq_m * s.d_eq_m)
        } else {
            s.sigma_f_pa
        },
        n_blocks: s.n_blocks,
        n_bonds: s.n_bonds,
        n_bonds_broken: s.n_broken,
        n_primary_fragments: s.n_primary_fragments,
        n_fragments: s.n_fragments,
        curve,
        wall_seconds: wall,
        kinetic_ratio,
    };
    let (pos, rot) = c.poses();
    let fragments = out
        .fragments
        .iter()
        .map(|f| {
            let area = f.area_m2;
            let (fd, fd_r2) = fragment_fd(c, &pos, &rot, &f.blocks, grid, bc);
            let v = f.volume_m3;
            FragmentRecord {
                parent_label: label,
                fragment_id: f.id,
                n_blocks: f.blocks.len(),
                morphology: Morphology {
                    volume_m3: v,
                    area_m2: area,
                    d_eq_m: f.d_eq_m,
                    a_m: f.a_m,
                    b_m: f.b_m,
                    c_m: f.c_m,
                    ei: f.b_m / f.a_m,
                    fi: f.c_m / f.b_m,
                    si: f.si,
                    convexity: f64::NAN,
                    fd,
                    fd_r2,
                },
            }
        })
        .collect();
    let rendering = render.then(|| {
        let (p0, q0): (Vec<DVec3>, Vec<DQuat>) =
            c.model.blocks.iter().map(|b| (b.x0_m, b.q0)).unzip();
        BreakageRendering {
            label,
            blocks_before: block_faces(c, &p0, &q0),
            blocks_after: block_faces(c, &pos, &rot),
            fragment_of_block: out.block_fragment.clone(),
        }
    });
    let view = grain_view(c, label, &out.block_fragment);
    Ok((outcome, fragments, rendering, view))
}

/// A stable fingerprint of what determines one grain's crush.
/// Fingerprint of one grain's crush: the crusher parameters used (a rate-sweep run changes the
/// velocity, a ParaView grain its frame interval), the fractal options, the label and the mesh.
pub(crate) fn fingerprint_of(
    params: &grainbreak_dem::Params,
    cfg: &StudyConfig,
    mesh: &TriMesh,
    label: u32,
) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    serde_json::to_string(params)
        .unwrap_or_default()
        .hash(&mut h);
    serde_json::to_string(&cfg.fractal)
        .unwrap_or_default()
        .hash(&mut h);
    cfg.strength.diameter.hash(&mut h);
    label.hash(&mut h);
    for v in &mesh.vertices {
        for c in v {
            c.to_bits().hash(&mut h);
        }
    }
    mesh.triangles.hash(&mut h);
    format!("{:016x}", h.finish())
}

/// The result a finished run left at `path`, when its fingerprint is `fp` (the resume rule of
/// the study's grains and of the rate sweep: same inputs, same result, so it is reused).
pub(crate) fn previous_result(path: &Path, fp: &str) -> Option<GrainJobResult> {
    let text = std::fs::read_to_string(path).ok()?;
    let prev: GrainJobResult = serde_json::from_str(&text).ok()?;
    (prev.fingerprint == fp).then_some(prev)
}

/// Writes a job's result atomically: a `result.json` present is always complete, which is what
/// [`previous_result`] relies on after a crash.
pub(crate) fn write_result(path: &Path, res: &GrainJobResult) -> Result<(), String> {
    let s = serde_json::to_string(res).map_err(|e| e.to_string())?;
    grainbreak_volume::atomic::write_atomic_bytes(path, s.as_bytes()).map_err(|e| e.to_string())
}
