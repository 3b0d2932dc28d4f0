//! The crusher: two platens close on the bonded-block grain until it fails.
//!
//! One [`Crusher::step`] is the algorithm of a PFC cycle:
//!
//! 1. bonds (parallel): total-form kinematics of each bond in block A's frame, linear parallel
//!    bond + linear part; breakage is *decided* here, nothing shared is written;
//! 2. unbonded contacts (parallel): exact-overlap narrow phase on the Verlet list, linear law;
//! 3. platens (parallel): half-space contacts with the blocks near them;
//! 4. forces summed per block in a fixed order (bonds, contacts, platens, each in index order),
//!    so the result does not depend on the number of threads;
//! 5. breakage applied (bond order), break events logged;
//! 6. local damping and leapfrog update of every block; platens moved; Verlet list refreshed
//!    when some block has moved more than half the margin.
//!
//! Platens: each platen moves at `platen_velocity_m_s` towards the other (the paper's 0.04 m/s
//! is taken per platen, so the gap closes at twice that), after a half-cosine velocity ramp of
//! `ramp_time_s`. The platen force reported is the compressive force on each platen.
//!
//! A broken bond keeps its contact frame glued to both blocks and acts as a linear frictional
//! contact there (PFC: the contact continues with its linear part), until the blocks have moved
//! apart or slid/rotated by more than 5 % of the bond length / 0.05 rad; it is then handed to
//! the geometric contact detection like any never-bonded pair.

pub use crate::bond_kernel::BondState;
use crate::bond_kernel::{event, BondTable, LANE_HIST, LANE_OUT};
use crate::bond_lanes::Lanes;
use crate::contact::broad::sweep_and_prune;
use crate::contact::narrow::{contact_or_gap, half_space, sat_axis, ContactGeom};
use crate::error::DemError;
use crate::force_filter::ForceFilter;
use crate::geometry::polyhedron::ConvexPolyhedron;
use crate::law::linear::linear_contact;
use crate::law::parallel_bond::BreakMode;
use crate::model::bond::linear_stiffness;
use crate::model::params::Params;
use crate::model::BlockModel;
use crate::motion::assembly_frequency::{lambda_max as assembly_lambda_max, BodyMass, Link};
use crate::motion::integrate::{rot_log, Body};
use crate::motion::timestep::{body_limits, critical_timestep, BodyStiffness};
use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashSet;

/// A force drop counts as the catastrophic failure only once this fraction of all bonds has
/// broken. A drop after one or two bonds at the platen contact is an asperity fracture (the
/// paper's Fig. 6 sawtooth), not the splitting failure: stopping there reported peaks of
/// millinewtons for some demo grains.
pub const MIN_BROKEN_FRACTION_FOR_FAILURE: f64 = 0.02;

#[derive(Clone, Copy, Debug)]
struct NearPair {
    a: u32,
    b: u32,
    kn: f64,
    ks: f64,
    fs: DVec3,
    /// The pair cannot touch before `path[a] + path[b]` exceeds this (set from the last gap).
    wake_path: f64,
    /// Last exact contact geometry and the path sum when it was computed: between refreshes
    /// the overlap is advanced with the relative normal velocity (PFC-style incremental
    /// update), the normal and point are kept.
    geom: Option<ContactGeom>,
    geom_path: f64,
}

/// Several blocks glued into one rigid body (`model::merge`): integrated as one body, the
/// members' poses and velocities follow from it.
#[derive(Clone, Debug)]
struct RigidGroup {
    members: Vec<u32>,
    body: Body,
    /// Member centroids in the group's body frame and member orientations relative to it.
    rel_x: Vec<DVec3>,
    rel_q: Vec<DQuat>,
    /// Orientation at the start (the frame of the body's bond stiffness matrix).
    q0: DQuat,
}

#[derive(Clone, Copy, Debug, Default)]
struct PairEval {
    fa: DVec3,
    ta: DVec3,
    fb: DVec3,
    tb: DVec3,
    energy: f64,
}

/// One row of the force-displacement table.
#[derive(Clone, Debug, Serialize)]
pub struct FdRow {
    pub step: u64,
    pub time_s: f64,
    pub gap_m: f64,
    pub displacement_m: f64,
    pub force_top_n: f64,
    pub force_bottom_n: f64,
    pub kinetic_j: f64,
    pub strain_j: f64,
    pub broken_tension: usize,
    pub broken_shear: usize,
}

/// One bond failure.
#[derive(Clone, Debug, Serialize)]
pub struct BreakEvent {
    pub step: u64,
    pub time_s: f64,
    pub bond: usize,
    pub block_a: u32,
    pub block_b: u32,
    pub mode: BreakMode,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub sigma_pa: f64,
    pub tau_pa: f64,
}

/// Block poses at one recorded instant (ParaView time series).
#[derive(Clone, Debug)]
pub struct Frame {
    pub step: u64,
    pub time_s: f64,
    pub pos: Vec<DVec3>,
    pub rot: Vec<DQuat>,
    /// Fragment of each block at this step: components of the intact-bond graph, numbered
    /// in the order of their smallest block (stable from frame to frame).
    pub fragment: Vec<u32>,
    /// Per bond: 0 intact, 1 broken in tension, 2 broken in shear.
    pub bond_state: Vec<u8>,
    /// Per bond: normal (with bending) and shear (with twist) stress of the intact bonds in
    /// this pose (Pa); 0 for broken ones and rigid links.
    pub bond_sigma_pa: Vec<f64>,
    pub bond_tau_pa: Vec<f64>,
    pub z_top_m: f64,
    pub z_bot_m: f64,
    /// Filtered platen forces (N).
    pub force_top_n: f64,
    pub force_bottom_n: f64,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Force fell below `drop_fraction` of the peak (catastrophic failure), then the extra
    /// closure was applied.
    Failure,
    /// The maximum platen closure was reached without the drop.
    MaxClosure,
    MaxSteps,
    /// Stopped by the caller (test drivers).
    Caller,
}

/// Which rule declared the failure (see [`Crusher::run`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureRule {
    /// The force fell below `drop_fraction` of the peak after the peak.
    ForceDrop,
    /// The largest bonded fragment fell below `split_largest_ratio` of the grain volume
    /// after the peak.
    Split,
}

/// What the progress callback sees.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    pub step: u64,
    pub closure_ratio: f64,
    pub force_n: f64,
    pub peak_n: f64,
    pub broken: usize,
}

/// The crusher state (see module docs).
pub struct Crusher {
    pub model: BlockModel,
    pub p: Params,
    /// Pose and velocity of every block (members of a rigid group included, kept in step with
    /// their group).
    pub bodies: Vec<Body>,
    pub bond_state: Vec<BondState>,
    /// World shape and world distinct vertices of each block, refreshed in place for the
    /// blocks whose contact geometry is recomputed.
    world: Vec<(ConvexPolyhedron, Vec<DVec3>)>,
    /// Rigid group of each block (`u32::MAX`: the block is a body of its own).
    group_of: Vec<u32>,
    groups: Vec<RigidGroup>,
    /// Bonds that are not rigid links, and those of them still evaluated (not yet released
    /// to the geometric contact detection).
    n_deformable_bonds: usize,
    n_live_bonds: usize,
    /// Packed bond constants for the force loop, and its per-bond outputs.
    bond_table: BondTable,
    /// Per block of four bonds: linear-part histories and outputs of the last step
    /// (`bond_kernel::LANE_HIST`, `LANE_OUT`), event bits per bond (`bond_kernel::event`).
    bond_hist: Vec<f64>,
    bond_out: Vec<f64>,
    bond_events: Vec<u8>,
    /// Normal and shear stress of each bond when it failed (Pa).
    bond_stress: Vec<[f64; 2]>,
    /// Where the CPU has AVX2 (and `use_vector_kernels` left it on): the vector lanes run.
    avx2: Option<crate::cpu::Avx2>,
    /// Block poses by field for the vector bond evaluation, refreshed every step.
    body_soa: crate::bond_lanes::BodySoa,
    near: Vec<NearPair>,
    near_eval: Vec<PairEval>,
    bond_pairs: HashSet<(u32, u32)>,
    verlet_x: Vec<DVec3>,
    verlet_q: Vec<DQuat>,
    pub margin_m: f64,
    max_margin_m: f64,
    last_rebuild_step: u64,
    fs_top: Vec<DVec3>,
    fs_bot: Vec<DVec3>,
    geom_top: Vec<Option<(ContactGeom, f64)>>,
    geom_bot: Vec<Option<(ContactGeom, f64)>>,
    /// The bodies with a platen contact at the last step (ascending): the only entries of
    /// `geom_top`, `geom_bot`, `fs_top` and `fs_bot` that are set.
    platen_touch: Vec<usize>,
    /// Enclosing radius of each block about its centroid (read every step; a copy out of the
    /// large `Block` structs).
    r_enc: Vec<f64>,
    /// `path_m` at the last Verlet rebuild (bounds the travel since, see `verlet_stale`).
    verlet_path: Vec<f64>,
    kn_wall: Vec<f64>,
    pub z_top_m: f64,
    pub z_bot_m: f64,
    pub z_top0_m: f64,
    pub z_bot0_m: f64,
    pub gap0_m: f64,
    pub time_s: f64,
    pub step_count: u64,
    pub dt_s: f64,
    pub dt_crit_s: f64,
    /// Per-block translational and rotational time-step limits sqrt(m/k), sqrt(I/k) (s), with
    /// a platen contact anywhere on the block (the bound behind `dt_crit_s`).
    pub dt_block_s: Vec<[f64; 2]>,
    /// Critical time step of the bonded assembly without platen contacts (s): the leapfrog
    /// limit `2 / omega_max` of its highest mode (`motion::assembly_frequency`). The
    /// automatic step is `timestep_safety` times the limit with the platen contacts of the
    /// last step added, re-evaluated every step (`auto_timestep`). `dt_crit_s` is the limit
    /// with a platen contact on every block, used to vet a fixed `dt_s`.
    pub dt_bonds_crit_s: f64,
    /// Highest eigenvalue omega^2 of the bonded assembly (rad^2/s^2) and the power
    /// iterations it took.
    pub lambda_bonds: f64,
    pub lambda_iters: usize,
    /// Smallest time step used so far (s).
    pub dt_min_s: f64,
    /// The time step follows the contacts (no fixed `dt_s`, and `dt_s` not set by the caller).
    auto_dt: bool,
    dt_set: f64,
    /// Bond-only stiffness matrices of the rigid bodies (groups first, then block
    /// `i` at `groups.len() + i`), in the initial frame.
    body_k: Vec<BodyStiffness>,
    forces: Vec<DVec3>,
    torques: Vec<DVec3>,
    /// Cumulative bound on how far any point of each block has moved (m).
    path_m: Vec<f64>,
    /// Rotation matrices of the blocks at the current step.
    rot: Vec<DMat3>,
    pub force_top_n: f64,
    pub force_bottom_n: f64,
    /// Low-pass of the platen forces that the peak and the failure rules read.
    force_filter: ForceFilter,
    /// Closure at which the failure rules are evaluated next (once per filter window).
    next_check_closure_m: f64,
    /// Filtered forces and energies sampled once per filter window of closure, for the
    /// quasi-static figures (independent of the output rows), and the next sampling closure.
    monitor_samples: Vec<MonitorSample>,
    next_sample_closure_m: f64,
    /// Filtered platen forces at the current step (N): the time-weighted mean over the last
    /// `force_window_closure_ratio` of closure.
    pub avg_top_n: f64,
    pub avg_bot_n: f64,
    pub strain_j: f64,
    pub work_j: f64,
    pub rows: Vec<FdRow>,
    pub breaks: Vec<BreakEvent>,
    pub n_tension: usize,
    pub n_shear: usize,
    pub peak_force_n: f64,
    pub peak_closure_m: f64,
    pub peak_step: u64,
    drop_closure_m: Option<f64>,
    /// The rule that declared the failure, once it has.
    pub failure_rule: Option<FailureRule>,
    /// Broken-bond count at the last fragment check, and the largest bonded fragment's share
    /// of the grain volume then (the check reruns only when bonds have broken since).
    split_checked_broken: usize,
    largest_fragment_ratio: f64,
    pub rebuilds: u64,
    /// Narrow-phase evaluations of unbonded pairs and of platen contacts so far.
    pub pair_evals: u64,
    /// Exact narrow-phase evaluations (separating axes + clipping) of unbonded pairs so far;
    /// the other awake pairs are advanced incrementally.
    pub exact_pair_evals: u64,
    pub platen_evals: u64,
    /// Interaction evaluations so far (bonds + contacts + platen contacts), for speed figures.
    pub interaction_updates: u64,
    /// Platens move and act (off in analytic tests of the bonds alone).
    pub platens_enabled: bool,
    /// Recorded poses every `vtk_every` steps.
    pub frames: Vec<Frame>,
}

/// Upper bound on the largest eigenvalue (rad^2/s^2) of a body's 6 x 6 stiffness block from
/// its translational and rotational limits `1 / omega` (`body_limits`).
fn platen_lambda(l: [f64; 2]) -> f64 {
    let sq = |t: f64| if t.is_finite() { 1.0 / (t * t) } else { 0.0 };
    sq(l[0]) + sq(l[1])
}

fn ramp_position(t: f64, v: f64, t_ramp: f64) -> f64 {
    if t_ramp <= 0.0 {
        return v * t;
    }
    if t < t_ramp {
        v * (0.5 * t
            - t_ramp / (2.0 * std::f64::consts::PI) * (std::f64::consts::PI * t / t_ramp).sin())
    } else {
        v * (0.5 * t_ramp + (t - t_ramp))
    }
}

fn ramp_velocity(t: f64, v: f64, t_ramp: f64) -> f64 {
    if t_ramp <= 0.0 || t >= t_ramp {
        v
    } else {
        v * 0.5 * (1.0 - (std::f64::consts::PI * t / t_ramp).cos())
    }
}

/// Rigid groups of blocks joined by rigid links: each block's group (`u32::MAX` for none) and
/// the groups with their mass, centroid and principal inertia (exact: member inertias moved
/// to the group centroid by the parallel-axis theorem).
fn rigid_groups(model: &BlockModel) -> (Vec<u32>, Vec<RigidGroup>) {
    let n = model.blocks.len();
    let label = crate::fragments::components(
        n,
        model
            .bonds
            .iter()
            .filter(|b| b.rigid)
            .map(|b| (b.a as usize, b.b as usize)),
    );
    let n_comp = label.iter().copied().max().map_or(0, |m| m + 1);
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); n_comp];
    for (i, &l) in label.iter().enumerate() {
        members[l].push(i as u32);
    }
    let mut group_of = vec![u32::MAX; n];
    let mut groups = Vec::new();
    for m in members.into_iter().filter(|m| m.len() > 1) {
        let blocks: Vec<&crate::model::block::Block> =
            m.iter().map(|&i| &model.blocks[i as usize]).collect();
        let mass: f64 = blocks.iter().map(|b| b.mass_kg).sum();
        let x = blocks.iter().map(|b| b.x0_m * b.mass_kg).sum::<DVec3>() / mass;
        let mut inertia = DMat3::ZERO;
        for b in &blocks {
            let r = DMat3::from_quat(b.q0);
            let d = b.x0_m - x;
            inertia += r * DMat3::from_diagonal(b.inertia_kg_m2) * r.transpose()
                + (DMat3::IDENTITY * d.length_squared()
                    - DMat3::from_cols(d * d.x, d * d.y, d * d.z))
                    * b.mass_kg;
        }
        let (rot, vals) = crate::geometry::pose::principal_rotation(inertia);
        let q = DQuat::from_mat3(&rot.transpose()).normalize();
        let body = Body::new(x, q, mass, DVec3::from_array(vals));
        for &i in &m {
            group_of[i as usize] = groups.len() as u32;
        }
        groups.push(RigidGroup {
            rel_x: blocks.iter().map(|b| rot * (b.x0_m - x)).collect(),
            rel_q: blocks
                .iter()
                .map(|b| (q.inverse() * b.q0).normalize())
                .collect(),
            members: m,
            q0: q,
            body,
        });
    }
    (group_of, groups)
}

impl Crusher {
    /// Set up a crush of `model`: bodies at rest in the posed frame, platens touching the
    /// highest and lowest block vertices, the time step from the stiffness sums.
    pub fn new(model: BlockModel, p: Params) -> Result<Crusher, DemError> {
        p.validate()?;
        let n = model.blocks.len();
        if n == 0 {
            return Err(DemError::Model("no blocks".into()));
        }
        let bodies: Vec<Body> = model
            .blocks
            .iter()
            .map(|b| Body::new(b.x0_m, b.q0, b.mass_kg, b.inertia_kg_m2))
            .collect();
        let mut z_top = f64::NEG_INFINITY;
        let mut z_bot = f64::INFINITY;
        for b in &model.blocks {
            let r = DMat3::from_quat(b.q0);
            for v in &b.verts {
                let z = (r * *v + b.x0_m).z;
                z_top = z_top.max(z);
                z_bot = z_bot.min(z);
            }
        }
        let kn_wall: Vec<f64> = model
            .blocks
            .iter()
            .map(|b| crate::model::bond::wall_stiffness(b, &p))
            .collect();
        let (group_of, groups) = rigid_groups(&model);
        // Centroid of the rigid body each block moves with.
        let body_x: Vec<DVec3> = (0..n)
            .map(|i| match group_of[i] {
                u32::MAX => model.blocks[i].x0_m,
                g => groups[g as usize].body.x,
            })
            .collect();
        // Time step from the stiffness matrices of each rigid body (bonds with their linear
        // part, platens anywhere on the enclosing ball of each of its blocks).
        let n_groups = groups.len();
        let body_index = |i: usize| match group_of[i] {
            u32::MAX => n_groups + i,
            g => g as usize,
        };
        let mut k = vec![BodyStiffness::default(); n_groups + n];
        for b in model.bonds.iter().filter(|b| !b.rigid) {
            let kn = b.section.kn_pa_m * b.section.area_m2 + b.kn_lin;
            let ks = b.section.ks_pa_m * b.section.area_m2 + b.ks_lin;
            let ra = DMat3::from_quat(model.blocks[b.a as usize].q0);
            let (e1, e2) = (ra * b.e1_a, ra * b.e2_a);
            for i in [b.a as usize, b.b as usize] {
                let arm = b.centroid0_m - body_x[i];
                let kb = &mut k[body_index(i)];
                kb.add_spring(b.normal0, kn, ks, arm);
                kb.add_rot(e1, b.section.kn_pa_m * b.section.i1_m4);
                kb.add_rot(e2, b.section.kn_pa_m * b.section.i2_m4);
                kb.add_rot(b.normal0, b.section.ks_pa_m * b.section.j_m4);
            }
        }
        // The same springs between rigid bodies, for the assembly's highest frequency.
        let mut links = Vec::new();
        for b in model.bonds.iter().filter(|b| !b.rigid) {
            let (ba, bb) = (body_index(b.a as usize), body_index(b.b as usize));
            if ba == bb {
                continue;
            }
            let kn = b.section.kn_pa_m * b.section.area_m2 + b.kn_lin;
            let ks = b.section.ks_pa_m * b.section.area_m2 + b.ks_lin;
            let ra = DMat3::from_quat(model.blocks[b.a as usize].q0);
            let (n, e1, e2) = (b.normal0, ra * b.e1_a, ra * b.e2_a);
            let outer = |u: DVec3, v: DVec3| DMat3::from_cols(u * v.x, u * v.y, u * v.z);
            links.push(Link {
                a: ba,
                b: bb,
                point_m: b.centroid0_m,
                k_trans: outer(n, n) * kn + (outer(e1, e1) + outer(e2, e2)) * ks,
                k_rot: outer(n, n) * (b.section.ks_pa_m * b.section.j_m4)
                    + outer(e1, e1) * (b.section.kn_pa_m * b.section.i1_m4)
                    + outer(e2, e2) * (b.section.kn_pa_m * b.section.i2_m4),
            });
        }
        // Bond-only stiffness and limit of each rigid body: the platens' share is added each
        // step for the bodies that touch them (`auto_timestep`).
        let body_k = k.clone();
        let body_mass_inertia = |bi: usize| -> (f64, DVec3, DMat3) {
            if bi < n_groups {
                let gb = &groups[bi].body;
                (gb.mass_kg, gb.inv_inertia.recip(), DMat3::from_quat(gb.q))
            } else {
                let b = &model.blocks[bi - n_groups];
                (b.mass_kg, b.inertia_kg_m2, DMat3::from_quat(b.q0))
            }
        };
        let masses: Vec<BodyMass> = (0..n_groups + n)
            .map(|bi| {
                let (m, inertia, r) = body_mass_inertia(bi);
                let x_m = if bi < n_groups {
                    groups[bi].body.x
                } else {
                    model.blocks[bi - n_groups].x0_m
                };
                BodyMass {
                    mass_kg: m,
                    inertia_kg_m2: inertia,
                    rot: r,
                    x_m,
                }
            })
            .collect();
        let (lambda_power, lambda_iters) = assembly_lambda_max(&masses, &links, 1e-6, 2000);
        let dt_bonds_crit = (0..n_groups + n)
            .filter(|&bi| bi < n_groups || group_of[bi - n_groups] == u32::MAX)
            .map(|bi| {
                let (m, inertia, r) = body_mass_inertia(bi);
                let l = body_limits(m, inertia, r, &body_k[bi]);
                l[0].min(l[1])
            })
            .fold(f64::INFINITY, f64::min);
        let mut k_platen = vec![BodyStiffness::default(); n_groups + n];
        for (i, blk) in model.blocks.iter().enumerate() {
            let kw = kn_wall[i];
            // Any point of the block's enclosing ball may touch a platen: its lever arm about
            // the body's centroid is at most |x_i - X| + r.
            let r = blk.r_enclosing_m + (blk.x0_m - body_x[i]).length();
            for kb in [&mut k[body_index(i)], &mut k_platen[body_index(i)]] {
                kb.add_spring(DVec3::Z, kw, kw / p.wall_stiffness_ratio, DVec3::ZERO);
                for e in [DVec3::X, DVec3::Y, DVec3::Z] {
                    kb.add_rot(e, kw.max(kw / p.wall_stiffness_ratio) * r * r);
                }
            }
        }
        // The platens' worst case on any body, as an eigenvalue bound (see `auto_timestep`).
        let lambda_platen_all = (0..n_groups + n)
            .filter(|&bi| bi < n_groups || group_of[bi - n_groups] == u32::MAX)
            .map(|bi| {
                let (m, inertia, r) = body_mass_inertia(bi);
                platen_lambda(body_limits(m, inertia, r, &k_platen[bi]))
            })
            .fold(0.0, f64::max);
        let dt_block: Vec<[f64; 2]> = (0..n)
            .map(|i| match group_of[i] {
                u32::MAX => {
                    let b = &model.blocks[i];
                    body_limits(
                        b.mass_kg,
                        b.inertia_kg_m2,
                        DMat3::from_quat(b.q0),
                        &k[n_groups + i],
                    )
                }
                g => {
                    let gb = &groups[g as usize].body;
                    body_limits(
                        gb.mass_kg,
                        gb.inv_inertia.recip(),
                        DMat3::from_quat(gb.q),
                        &k[g as usize],
                    )
                }
            })
            .collect();
        // The largest body frequency (neighbours fixed) is a Rayleigh quotient of the same
        // operator, so it bounds omega_max^2 from below too: taking the larger of the two keeps
        // the estimate safe should the power iteration stop short of convergence.
        let lambda_bonds = if lambda_power > 0.0 && dt_bonds_crit.is_finite() {
            lambda_power.max(1.0 / (dt_bonds_crit * dt_bonds_crit))
        } else {
            lambda_power
        };
        // The leapfrog limit 2 / omega_max of the bonded assembly, with the platens' worst
        // case added (`motion::assembly_frequency`); PFC's per-body bound where there are no
        // bonds between bodies.
        let (dt_crit, dt_bonds_crit) = if lambda_bonds > 0.0 {
            (
                2.0 / (lambda_bonds + lambda_platen_all).sqrt(),
                2.0 / lambda_bonds.sqrt(),
            )
        } else {
            let dt_crit = critical_timestep(&dt_block);
            (dt_crit, dt_bonds_crit.max(dt_crit))
        };
        if !(dt_crit.is_finite() && dt_crit > 0.0) {
            return Err(DemError::Model(format!(
                "critical time step {dt_crit} is not usable"
            )));
        }
        let dt = match p.dt_s {
            Some(dt) if dt > dt_crit => {
                return Err(DemError::param(
                    "dt_s",
                    format!("{dt:.3e} s exceeds the critical time step {dt_crit:.3e} s: the run would be unstable"),
                ))
            }
            Some(dt) => dt,
            None => p.timestep_safety * dt_crit,
        };
        let bond_pairs: HashSet<(u32, u32)> = model
            .bonds
            .iter()
            .map(|b| (b.a.min(b.b), b.a.max(b.b)))
            .collect();
        let mean_r = model.blocks.iter().map(|b| b.r_eq_m).sum::<f64>() / n as f64;
        let n_deformable = model.bonds.iter().filter(|b| !b.rigid).count();
        let nb = model.bonds.len();
        let mut c = Crusher {
            bond_state: vec![
                BondState {
                    intact: true,
                    released: false,
                };
                nb
            ],
            bond_table: BondTable::new(&model.bonds),
            bond_hist: vec![0.0; LANE_HIST * nb.div_ceil(4)],
            bond_out: vec![0.0; LANE_OUT * nb.div_ceil(4)],
            bond_events: vec![0; 4 * nb.div_ceil(4)],
            bond_stress: vec![[0.0; 2]; 4 * nb.div_ceil(4)],
            avx2: crate::cpu::Avx2::detect(),
            body_soa: Default::default(),
            world: model
                .blocks
                .iter()
                .map(|b| (b.shape.clone(), b.verts.clone()))
                .collect(),
            group_of,
            groups,
            n_deformable_bonds: n_deformable,
            n_live_bonds: n_deformable,
            near: Vec::new(),
            near_eval: Vec::new(),
            bond_pairs,
            verlet_x: Vec::new(),
            verlet_q: Vec::new(),
            margin_m: p.contact_margin_ratio * mean_r,
            max_margin_m: mean_r,
            last_rebuild_step: 0,
            fs_top: vec![DVec3::ZERO; n],
            fs_bot: vec![DVec3::ZERO; n],
            geom_top: vec![None; n],
            geom_bot: vec![None; n],
            platen_touch: Vec::new(),
            verlet_path: vec![0.0; n],
            r_enc: model.blocks.iter().map(|b| b.r_enclosing_m).collect(),
            kn_wall,
            z_top_m: z_top,
            z_bot_m: z_bot,
            z_top0_m: z_top,
            z_bot0_m: z_bot,
            gap0_m: z_top - z_bot,
            time_s: 0.0,
            step_count: 0,
            dt_s: dt,
            dt_crit_s: dt_crit,
            dt_block_s: dt_block,
            dt_bonds_crit_s: dt_bonds_crit,
            lambda_bonds,
            lambda_iters,
            dt_min_s: f64::INFINITY,
            auto_dt: p.dt_s.is_none(),
            dt_set: dt,
            body_k,
            forces: vec![DVec3::ZERO; n],
            torques: vec![DVec3::ZERO; n],
            path_m: vec![0.0; n],
            rot: vec![DMat3::IDENTITY; n],
            force_top_n: 0.0,
            force_bottom_n: 0.0,
            force_filter: ForceFilter::new(p.force_window_closure_ratio * (z_top - z_bot)),
            next_check_closure_m: 0.0,
            monitor_samples: Vec::new(),
            next_sample_closure_m: 0.0,
            avg_top_n: 0.0,
            avg_bot_n: 0.0,
            strain_j: 0.0,
            work_j: 0.0,
            rows: Vec::new(),
            breaks: Vec::new(),
            n_tension: 0,
            n_shear: 0,
            peak_force_n: 0.0,
            peak_closure_m: 0.0,
            peak_step: 0,
            drop_closure_m: None,
            failure_rule: None,
            split_checked_broken: 0,
            largest_fragment_ratio: 1.0,
            rebuilds: 0,
            pair_evals: 0,
            exact_pair_evals: 0,
            platen_evals: 0,
            interaction_updates: 0,
            platens_enabled: true,
            frames: Vec::new(),
            bodies,
            model,
            p,
        };
        c.rebuild_near();
        Ok(c)
    }

    /// World shape and world distinct vertices of block i.
    fn world_shape_verts(&self, i: usize) -> (ConvexPolyhedron, Vec<DVec3>) {
        let b = &self.bodies[i];
        let r = DMat3::from_quat(b.q);
        let verts = self.model.blocks[i]
            .verts
            .iter()
            .map(|v| r * *v + b.x)
            .collect();
        (self.model.blocks[i].shape.transformed(r, b.x), verts)
    }

    /// Rebuild the Verlet list: sweep and prune on the world boxes, then drop pairs handled by
    /// a bond and pairs whose face-normal gap exceeds the margin. Shear histories carry over.
    fn rebuild_near(&mut self) {
        let n = self.bodies.len();
        let shapes: Vec<(ConvexPolyhedron, Vec<DVec3>)> = (0..n)
            .into_par_iter()
            .map(|i| self.world_shape_verts(i))
            .collect();
        let (lo, hi): (Vec<DVec3>, Vec<DVec3>) = shapes
            .iter()
            .map(|s| {
                s.1.iter()
                    .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(l, h), v| {
                        (l.min(*v), h.max(*v))
                    })
            })
            .unzip();
        let cand = sweep_and_prune(&lo, &hi, self.margin_m);
        let margin = self.margin_m;
        let keep: Vec<(u32, u32)> = cand
            .par_iter()
            .filter(|&&(a, b)| !self.bond_pairs.contains(&(a, b)))
            .filter(|&&(a, b)| {
                let g = self.group_of[a as usize];
                g == u32::MAX || g != self.group_of[b as usize]
            })
            .filter(|&&(a, b)| {
                let (sa, sb) = (&shapes[a as usize], &shapes[b as usize]);
                sat_axis(&sa.0, &sa.1, &sb.0, &sb.1).0 <= margin
            })
            .copied()
            .collect();
        let old = std::mem::take(&mut self.near);
        let mut near = Vec::with_capacity(keep.len());
        for (a, b) in keep {
            let fs = old
                .binary_search_by(|q| (q.a, q.b).cmp(&(a, b)))
                .map(|k| old[k].fs)
                .unwrap_or(DVec3::ZERO);
            let (kn, ks) = linear_stiffness(
                &self.model.blocks[a as usize],
                &self.model.blocks[b as usize],
                &self.p,
            );
            near.push(NearPair {
                a,
                b,
                kn,
                ks,
                fs,
                wake_path: 0.0,
                geom: None,
                geom_path: 0.0,
            });
        }
        self.near = near;
        self.near_eval = vec![PairEval::default(); self.near.len()];
        self.verlet_x = self.bodies.iter().map(|b| b.x).collect();
        self.verlet_q = self.bodies.iter().map(|b| b.q).collect();
        self.verlet_path.clone_from(&self.path_m);
        self.rebuilds += 1;
    }

    fn verlet_stale(&self) -> bool {
        let half = 0.5 * self.margin_m;
        self.bodies.iter().enumerate().any(|(i, b)| {
            // The travel of the body's points since the rebuild is at most the growth of its
            // path (speeds times dt, summed): below that no rotation logarithm is needed (the
            // factor covers the rounding of both sums).
            if self.path_m[i] - self.verlet_path[i] <= 0.999 * half {
                return false;
            }
            let ang = rot_log(b.q * self.verlet_q[i].inverse()).length();
            (b.x - self.verlet_x[i]).length() + ang * self.model.blocks[i].r_enclosing_m > half
        })
    }

    /// Time step for the coming step: `timestep_safety` times the leapfrog limit `2 / omega`
    /// of the assembly with the platen contacts of the last step (as PFC computes the step
    /// from the current contacts). `omega^2 <= lambda_bonds + lambda_platen` (Weyl's
    /// inequality: the platen springs add a positive semi-definite, block-diagonal term), and
    /// the platen term of a body is bounded by the sum of its translational and rotational
    /// eigenvalues (a positive semi-definite 6 x 6 block's largest eigenvalue is at most the
    /// sum of its diagonal blocks'). Each contact is a spring (kn_wall, kn_wall /
    /// wall_stiffness_ratio) at its contact point, brought into the body's initial frame.
    /// Unbonded block-block contacts are left out as before: they replace broken bonds of
    /// about the same stiffness, and the broken bonds stay in `lambda_bonds` (which only
    /// falls as bonds break). Without bonds between bodies (`lambda_bonds` = 0) the step is
    /// PFC's per-body bound, as before.
    fn auto_timestep(&self) -> f64 {
        let n_groups = self.groups.len();
        let bonded = self.lambda_bonds > 0.0;
        let mut touched: Vec<(usize, BodyStiffness)> = Vec::new();
        for &i in &self.platen_touch {
            for cache in [&self.geom_top[i], &self.geom_bot[i]] {
                let Some((g, _)) = cache else { continue };
                let bi = match self.group_of[i] {
                    u32::MAX => n_groups + i,
                    gi => gi as usize,
                };
                let (x, q, q0) = if bi < n_groups {
                    let gr = &self.groups[bi];
                    (gr.body.x, gr.body.q, gr.q0)
                } else {
                    (self.bodies[i].x, self.bodies[i].q, self.model.blocks[i].q0)
                };
                let to0 = DMat3::from_quat(q0 * q.inverse());
                let k = match touched.iter().position(|t| t.0 == bi) {
                    Some(t) => &mut touched[t].1,
                    None => {
                        let k0 = if bonded {
                            BodyStiffness::default()
                        } else {
                            self.body_k[bi]
                        };
                        touched.push((bi, k0));
                        &mut touched.last_mut().unwrap().1
                    }
                };
                let kw = self.kn_wall[i];
                k.add_spring(
                    to0 * g.normal,
                    kw,
                    kw / self.p.wall_stiffness_ratio,
                    to0 * (g.point - x),
                );
            }
        }
        // Bonded: 2 / sqrt(lambda_bonds + the largest platen term). Without bonds between
        // bodies: PFC's smallest body limit (bonds and platen springs of that body).
        let mut lim = self.dt_bonds_crit_s;
        let mut lambda_platen: f64 = 0.0;
        for (bi, k) in &touched {
            let (m, inertia, q0) = if *bi < n_groups {
                let gb = &self.groups[*bi];
                (gb.body.mass_kg, gb.body.inv_inertia.recip(), gb.q0)
            } else {
                let b = &self.model.blocks[*bi - n_groups];
                (b.mass_kg, b.inertia_kg_m2, b.q0)
            };
            let l = body_limits(m, inertia, DMat3::from_quat(q0), k);
            if bonded {
                lambda_platen = lambda_platen.max(platen_lambda(l));
            } else {
                lim = lim.min(l[0]).min(l[1]);
            }
        }
        if bonded {
            lim = 2.0 / (self.lambda_bonds + lambda_platen).sqrt();
        }
        self.p.timestep_safety * lim
    }

    /// Platen closure so far (m).
    pub fn closure_m(&self) -> f64 {
        self.gap0_m - (self.z_top_m - self.z_bot_m)
    }

    /// Mean of the two platen forces (N).
    pub fn platen_force_n(&self) -> f64 {
        0.5 * (self.force_top_n + self.force_bottom_n)
    }

    pub fn kinetic_j(&self) -> f64 {
        self.bodies.iter().map(|b| b.kinetic()).sum()
    }

    /// One cycle (see module docs).
    pub fn step(&mut self) -> Result<(), DemError> {
        let mu = self.p.friction;
        if self.auto_dt {
            if self.dt_s == self.dt_set {
                self.dt_s = self.auto_timestep();
                self.dt_set = self.dt_s;
            } else {
                // The caller set dt_s (analytic tests): keep it.
                self.auto_dt = false;
            }
        }
        self.dt_min_s = self.dt_min_s.min(self.dt_s);
        let dt = self.dt_s;
        // 1. Bonds.
        {
            let bodies = &self.bodies;
            let table = &self.bond_table;
            // The lanes form the rotation matrices themselves; the scalar path reads them.
            if self.avx2.is_some() {
                self.body_soa.refresh(bodies);
            } else {
                self.rot
                    .par_iter_mut()
                    .with_min_len(512)
                    .zip(bodies.par_iter())
                    .for_each(|(r, b)| *r = DMat3::from_quat(b.q));
            }
            let rot = &self.rot;
            let body_soa = &self.body_soa;
            // Four bonds at a time in lanes (`bond_lanes`, bit for bit the scalar `eval`).
            let avx2 = self.avx2;
            let states = &self.bond_state;
            let nb = states.len();
            // Tasks of 32 blocks (128 bonds).
            const BLOCKS: usize = 32;
            self.bond_out
                .par_chunks_mut(LANE_OUT * BLOCKS)
                .zip(self.bond_hist.par_chunks_mut(LANE_HIST * BLOCKS))
                .zip(self.bond_events.par_chunks_mut(4 * BLOCKS))
                .zip(self.bond_stress.par_chunks_mut(4 * BLOCKS))
                .enumerate()
                .for_each(|(c, (((out, hist), events), stress))| {
                    let k0 = 4 * BLOCKS * c;
                    let st = &states[k0..(k0 + 4 * BLOCKS).min(nb)];
                    let lanes = Lanes {
                        hist,
                        out,
                        events,
                        stress,
                    };
                    table.eval_blocks(BLOCKS * c, st, bodies, rot, body_soa, mu, avx2, lanes);
                });
        }
        // 2-3. Unbonded contacts and platens need world shapes of the blocks involved. A pair
        // last seen apart by a gap g sleeps until its blocks may have moved by max(g, refresh)
        // in total. The floor matters for pairs that touch without overlapping (unbonded
        // Voronoi neighbours: gap 0): without it ~60 % of the awake pairs were clipped exactly
        // every step on sand_finer.stl (a quarter of the run time). A contact that starts while
        // a pair sleeps is found at most `refresh` of block travel late, the same tolerance
        // with which the geometry of existing contacts is refreshed; the relative approach of
        // neighbours over that travel is far smaller (see crates/dem/README.md for the effect
        // on the results).
        let n = self.bodies.len();
        let mut involved = vec![false; n];
        let mut awake = Vec::with_capacity(self.near.len());
        let refresh = 0.01 * self.margin_m;
        let travel = ramp_position(self.time_s, self.p.platen_velocity_m_s, self.p.ramp_time_s);
        for (k, q) in self.near.iter_mut().enumerate() {
            let path = self.path_m[q.a as usize] + self.path_m[q.b as usize];
            self.near_eval[k] = PairEval::default();
            if path >= q.wake_path {
                awake.push(k);
                if q.geom.is_none() || path - q.geom_path > refresh {
                    involved[q.a as usize] = true;
                    involved[q.b as usize] = true;
                    self.exact_pair_evals += 1;
                }
            } else {
                q.fs = DVec3::ZERO;
            }
        }
        let mut near_top = Vec::new();
        let mut near_bot = Vec::new();
        if self.platens_enabled {
            for i in 0..n {
                let blk = &self.model.blocks[i];
                let b = &self.bodies[i];
                let r = self.r_enc[i];
                if b.x.z + r <= self.z_top_m && b.x.z - r >= self.z_bot_m {
                    continue;
                }
                // Exact vertex extent along z: third row of the rotation.
                let rz = DMat3::from_quat(b.q).row(2);
                let (mut zmin, mut zmax) = (f64::INFINITY, f64::NEG_INFINITY);
                for v in &blk.verts {
                    let z = rz.dot(*v);
                    zmin = zmin.min(z);
                    zmax = zmax.max(z);
                }
                let stale = |c: &Option<(ContactGeom, f64)>| {
                    c.is_none_or(|(_, gp)| self.path_m[i] + travel - gp > refresh)
                };
                if b.x.z + zmax > self.z_top_m {
                    near_top.push(i);
                    involved[i] |= stale(&self.geom_top[i]);
                }
                if b.x.z + zmin < self.z_bot_m {
                    near_bot.push(i);
                    involved[i] |= stale(&self.geom_bot[i]);
                }
            }
        }
        self.pair_evals += awake.len() as u64;
        let awake_n = awake.len();
        self.platen_evals += (near_top.len() + near_bot.len()) as u64;
        {
            // World shapes of the blocks whose contact geometry is refreshed this step, updated
            // in place (no allocation).
            let bodies = &self.bodies;
            let blocks = &self.model.blocks;
            let involved = &involved;
            self.world
                .par_iter_mut()
                .with_min_len(256)
                .enumerate()
                .filter(|(i, _)| involved[*i])
                .for_each(|(i, w)| {
                    let b = &bodies[i];
                    let r = DMat3::from_quat(b.q);
                    blocks[i].shape.transform_into(r, b.x, &mut w.0);
                    for (o, v) in w.1.iter_mut().zip(&blocks[i].verts) {
                        *o = r * *v + b.x;
                    }
                });
        }
        let pair_out: Vec<(usize, PairEval, DVec3, f64, Option<ContactGeom>, f64)> = {
            let bodies = &self.bodies;
            let shapes = &self.world;
            let near = &self.near;
            let path = &self.path_m;
            // Parallel regions are few and coarse: a step is ~0.5 ms of work, and rayon's
            // fork-join cost per region is of the order of the work of a small one.
            awake
                .par_iter()
                .with_min_len(64)
                .map(|&k| {
                    let q = &near[k];
                    let (a, b) = (q.a as usize, q.b as usize);
                    let (ba, bb) = (&bodies[a], &bodies[b]);
                    let mut ev = PairEval::default();
                    let psum = path[a] + path[b];
                    let (g, gpath) = match q.geom {
                        Some(mut g) if psum - q.geom_path <= refresh => {
                            let vrel = (bb.v + bb.w.cross(g.point - bb.x))
                                - (ba.v + ba.w.cross(g.point - ba.x));
                            g.overlap_m -= vrel.dot(g.normal) * dt;
                            (g, q.geom_path)
                        }
                        _ => {
                            let (sa, sb) = (&shapes[a], &shapes[b]);
                            match contact_or_gap(&sa.0, &sa.1, &sb.0, &sb.1) {
                                Ok(g) => (g, psum),
                                // Not in contact: sleep until the blocks may have moved by
                                // the gap, and at least by the geometry refresh distance (a
                                // pair that merely touches reports a zero gap and would
                                // otherwise be recomputed exactly every step; see above).
                                Err(gap) => {
                                    return (k, ev, DVec3::ZERO, psum + gap.max(refresh), None, 0.0)
                                }
                            }
                        }
                    };
                    if g.overlap_m <= 0.0 {
                        return (k, ev, DVec3::ZERO, 0.0, Some(g), gpath);
                    }
                    let vrel =
                        (bb.v + bb.w.cross(g.point - bb.x)) - (ba.v + ba.w.cross(g.point - ba.x));
                    let vt = vrel - g.normal * vrel.dot(g.normal);
                    let mag = q.fs.length();
                    let mut fs = q.fs - g.normal * q.fs.dot(g.normal);
                    let l = fs.length();
                    if l > 0.0 {
                        fs *= mag / l;
                    }
                    let o = linear_contact(g.overlap_m, vt * dt, fs, q.kn, q.ks, mu);
                    let f = g.normal * o.f_n + o.f_s;
                    ev.fb = f;
                    ev.tb = (g.point - bb.x).cross(f);
                    ev.fa = -f;
                    ev.ta = -(g.point - ba.x).cross(f);
                    ev.energy = o.energy_j;
                    (k, ev, o.f_s, 0.0, Some(g), gpath)
                })
                .collect()
        };
        for (k, ev, fs, wake, geom, gpath) in pair_out {
            self.near_eval[k] = ev;
            self.near[k].fs = fs;
            self.near[k].wake_path = wake;
            self.near[k].geom = geom;
            self.near[k].geom_path = gpath;
        }
        // Platen contacts: exact half-space overlap, refreshed like the block pairs; in between
        // the overlap advances with the approach speed of block point and platen.
        let v_pl = if self.platens_enabled {
            ramp_velocity(self.time_s, self.p.platen_velocity_m_s, self.p.ramp_time_s)
        } else {
            0.0
        };
        // (block, force, moment, normal force, contact energy, shear history, new cache).
        type PlatenHit = (
            usize,
            DVec3,
            DVec3,
            f64,
            f64,
            DVec3,
            Option<(ContactGeom, f64)>,
        );
        let platen = |list: &[usize],
                      top: bool,
                      fs_hist: &[DVec3],
                      cache: &[Option<(ContactGeom, f64)>]|
         -> Vec<PlatenHit> {
            list.par_iter()
                .with_min_len(32)
                .filter_map(|&i| {
                    let (nrm, d) = if top {
                        (DVec3::Z, self.z_top_m)
                    } else {
                        (-DVec3::Z, -self.z_bot_m)
                    };
                    let b = &self.bodies[i];
                    let psum = self.path_m[i] + travel;
                    let (g, gp) = match cache[i] {
                        Some((mut g, gp)) if psum - gp <= refresh => {
                            let v = b.v + b.w.cross(g.point - b.x);
                            g.overlap_m += (v.dot(nrm) + v_pl) * dt;
                            (g, gp)
                        }
                        _ => (half_space(&self.world[i].0, nrm, d)?, psum),
                    };
                    if g.overlap_m <= 0.0 {
                        return None;
                    }
                    let v = b.v + b.w.cross(g.point - b.x);
                    let vt = v - g.normal * v.dot(g.normal);
                    let kn = self.kn_wall[i];
                    let ks = kn / self.p.wall_stiffness_ratio;
                    let o = linear_contact(g.overlap_m, vt * dt, fs_hist[i], kn, ks, mu);
                    let f = g.normal * o.f_n + o.f_s;
                    Some((
                        i,
                        f,
                        (g.point - b.x).cross(f),
                        o.f_n,
                        o.energy_j,
                        o.f_s,
                        Some((g, gp)),
                    ))
                })
                .collect()
        };
        let top = platen(&near_top, true, &self.fs_top, &self.geom_top);
        let bot = platen(&near_bot, false, &self.fs_bot, &self.geom_bot);
        for &i in &self.platen_touch {
            self.geom_top[i] = None;
            self.geom_bot[i] = None;
            self.fs_top[i] = DVec3::ZERO;
            self.fs_bot[i] = DVec3::ZERO;
        }
        for t in &top {
            self.geom_top[t.0] = t.6;
        }
        for t in &bot {
            self.geom_bot[t.0] = t.6;
        }
        self.platen_touch.clear();
        self.platen_touch
            .extend(top.iter().map(|t| t.0).chain(bot.iter().map(|t| t.0)));
        self.platen_touch.sort_unstable();
        self.platen_touch.dedup();

        // 4. Fixed-order accumulation.
        for f in self.forces.iter_mut() {
            *f = DVec3::ZERO;
        }
        for t in self.torques.iter_mut() {
            *t = DVec3::ZERO;
        }
        let mut strain = 0.0;
        // A scatter in bond order (a per-body gather of the same sums was slower on one thread:
        // it reads the output blocks out of order). Bonds come in runs of one block A (they are
        // numbered by block): A's sums stay in registers over its run, the same additions in
        // the same order.
        let (mut cur, mut f_cur, mut t_cur) = (usize::MAX, DVec3::ZERO, DVec3::ZERO);
        for (k, b) in self.bond_table.hot.iter().enumerate() {
            // Lane block layout of `bond_kernel::LANE_OUT`; the force on A is minus that on B
            // (`x + (-y)` and `x - y` are the same IEEE operation).
            let o = &self.bond_out[LANE_OUT * (k / 4) + k % 4..];
            let fb = DVec3::new(o[0], o[4], o[8]);
            let ta = DVec3::new(o[12], o[16], o[20]);
            let tb = DVec3::new(o[24], o[28], o[32]);
            let a = b.a as usize;
            if a != cur {
                if cur != usize::MAX {
                    (self.forces[cur], self.torques[cur]) = (f_cur, t_cur);
                }
                (cur, f_cur, t_cur) = (a, self.forces[a], self.torques[a]);
            }
            f_cur -= fb;
            t_cur += ta;
            // b != a = cur: B's entry is not the one held in registers.
            self.forces[b.b as usize] += fb;
            self.torques[b.b as usize] += tb;
            strain += o[36];
        }
        if cur != usize::MAX {
            (self.forces[cur], self.torques[cur]) = (f_cur, t_cur);
        }
        for (ev, q) in self.near_eval.iter().zip(&self.near) {
            self.forces[q.a as usize] += ev.fa;
            self.torques[q.a as usize] += ev.ta;
            self.forces[q.b as usize] += ev.fb;
            self.torques[q.b as usize] += ev.tb;
            strain += ev.energy;
        }
        let (mut ft, mut fb) = (0.0, 0.0);
        for &(i, f, t, fnorm, e, fs, _) in &top {
            self.forces[i] += f;
            self.torques[i] += t;
            self.fs_top[i] = fs;
            ft += fnorm;
            strain += e;
        }
        for &(i, f, t, fnorm, e, fs, _) in &bot {
            self.forces[i] += f;
            self.torques[i] += t;
            self.fs_bot[i] = fs;
            fb += fnorm;
            strain += e;
        }
        if self.p.gravity_m_s2 > 0.0 {
            for (i, b) in self.bodies.iter().enumerate() {
                self.forces[i].z -= b.mass_kg * self.p.gravity_m_s2;
            }
        }
        self.force_top_n = ft;
        self.force_bottom_n = fb;
        self.strain_j = strain;
        self.interaction_updates += (self.n_live_bonds + awake_n + top.len() + bot.len()) as u64;

        // 5. Apply breakage and releases in bond order.
        let mut released = false;
        let nb = self.bond_state.len();
        // Almost every step has no event (an empty list does not allocate).
        let hits: Vec<usize> = (0..nb).filter(|&k| self.bond_events[k] != 0).collect();
        for k in hits {
            let ev = self.bond_events[k];
            let b = &self.model.bonds[k];
            let brk = if ev & event::TENSION != 0 {
                Some(BreakMode::Tension)
            } else if ev & event::SHEAR != 0 {
                Some(BreakMode::Shear)
            } else {
                None
            };
            if let Some(mode) = brk {
                if self.bond_state[k].intact {
                    let (ia, ib) = (b.a as usize, b.b as usize);
                    let (ba, bb) = (&self.bodies[ia], &self.bodies[ib]);
                    let (ra, rb) = (DMat3::from_quat(ba.q), DMat3::from_quat(bb.q));
                    let point = self.bond_table.point(k, ba, bb, &ra, &rb);
                    let [sigma, tau] = self.bond_stress[k];
                    self.bond_state[k].intact = false;
                    match mode {
                        BreakMode::Tension => self.n_tension += 1,
                        BreakMode::Shear => self.n_shear += 1,
                    }
                    self.breaks.push(BreakEvent {
                        step: self.step_count,
                        time_s: self.time_s,
                        bond: k,
                        block_a: b.a,
                        block_b: b.b,
                        mode,
                        x_m: point.x,
                        y_m: point.y,
                        z_m: point.z,
                        sigma_pa: sigma,
                        tau_pa: tau,
                    });
                }
            }
            if ev & event::RELEASE != 0 && !self.bond_state[k].released {
                self.bond_state[k].released = true;
                self.n_live_bonds -= 1;
                let key = (b.a.min(b.b), b.a.max(b.b));
                self.bond_pairs.remove(&key);
                // Hand the pair to the Verlet list directly (no rebuild needed: the blocks were
                // touching a moment ago).
                if self
                    .near
                    .binary_search_by(|q| (q.a, q.b).cmp(&key))
                    .is_err()
                {
                    let (kn, ks) = (b.kn_lin, b.ks_lin);
                    self.near.push(NearPair {
                        a: key.0,
                        b: key.1,
                        kn,
                        ks,
                        fs: DVec3::ZERO,
                        wake_path: 0.0,
                        geom: None,
                        geom_path: 0.0,
                    });
                    released = true;
                }
            }
        }

        // 6. Integrate, move platens, refresh the Verlet list.
        let alpha = self.p.local_damping;
        let group_of = &self.group_of;
        let avx2 = self.avx2;
        self.bodies
            .par_chunks_mut(4)
            .with_min_len(64)
            .zip(self.forces.par_chunks(4).zip(self.torques.par_chunks(4)))
            .enumerate()
            .for_each(|(c, (b, (f, t)))| {
                // Members of a rigid group move with it (below).
                let mask = std::array::from_fn(|j| j < b.len() && group_of[4 * c + j] == u32::MAX);
                crate::motion::integrate_lanes::step4(b, f, t, mask, dt, alpha, avx2);
            });
        for g in &mut self.groups {
            // Resultant on the group about its centroid, members in index order.
            let (mut f, mut t) = (DVec3::ZERO, DVec3::ZERO);
            for &i in &g.members {
                let i = i as usize;
                f += self.forces[i];
                t += self.torques[i] + (self.bodies[i].x - g.body.x).cross(self.forces[i]);
            }
            g.body.step(f, t, dt, alpha);
            let r = DMat3::from_quat(g.body.q);
            for (k, &i) in g.members.iter().enumerate() {
                let b = &mut self.bodies[i as usize];
                let arm = r * g.rel_x[k];
                b.x = g.body.x + arm;
                b.q = (g.body.q * g.rel_q[k]).normalize();
                b.v = g.body.v + g.body.w.cross(arm);
                b.w = g.body.w;
                // Member angular momentum about its own centroid, so that the members' kinetic
                // energies add up to the group's (Koenig).
                let rb = DMat3::from_quat(b.q);
                b.l = rb * (b.inv_inertia.recip() * (rb.transpose() * b.w));
            }
        }
        for (i, b) in self.bodies.iter().enumerate() {
            self.path_m[i] += (b.v.length() + b.w.length() * self.r_enc[i]) * dt;
        }
        let v_now = if self.platens_enabled {
            ramp_velocity(self.time_s, self.p.platen_velocity_m_s, self.p.ramp_time_s)
        } else {
            0.0
        };
        self.work_j += (ft + fb) * v_now * dt;
        self.time_s += dt;
        self.step_count += 1;
        if self.platens_enabled {
            let s = ramp_position(self.time_s, self.p.platen_velocity_m_s, self.p.ramp_time_s);
            self.z_top_m = self.z_top0_m - s;
            self.z_bot_m = self.z_bot0_m + s;
        }
        if released {
            self.near.sort_by_key(|q| (q.a, q.b));
            self.near_eval.resize(self.near.len(), PairEval::default());
        }
        if self.verlet_stale() {
            // Fast-moving fragments after failure would trigger a rebuild every few steps:
            // widen the margin instead (pairs inside it sleep until they can touch).
            if self.step_count - self.last_rebuild_step < 20 {
                self.margin_m = (2.0 * self.margin_m).min(self.max_margin_m);
            }
            self.last_rebuild_step = self.step_count;
            self.rebuild_near();
        }
        Ok(())
    }
}

/// One sample of the failure monitor: filtered platen forces and the energies at a step.
#[derive(Clone, Copy, Debug)]
struct MonitorSample {
    step: u64,
    force_top_n: f64,
    force_bottom_n: f64,
    kinetic_j: f64,
    strain_j: f64,
}

/// Quasi-static figures of a run before its peak.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct QuasiStatic {
    /// Largest |F_top - F_bottom| / mean over the monitor samples (one per filter window of
    /// closure) before the peak with a force above 20 % of it.
    pub max_force_mismatch: f64,
    /// Largest kinetic / strain energy ratio over the same rows.
    pub max_kinetic_strain_ratio: f64,
}

impl Crusher {
    fn record(&mut self) -> Result<(), DemError> {
        let ke = self.kinetic_j();
        if !ke.is_finite()
            || self
                .bodies
                .iter()
                .any(|b| !b.x.is_finite() || !b.v.is_finite())
        {
            return Err(DemError::Unstable {
                step: self.step_count,
                reason: "non-finite block state".into(),
            });
        }
        if self.platens_enabled && ke > 2.0 * self.work_j + 1e-12 {
            return Err(DemError::Unstable {
                step: self.step_count,
                reason: format!(
                    "kinetic energy {ke:.3e} J exceeds twice the work done by the platens ({:.3e} J): \
                     energy blow-up (time step too large?)",
                    self.work_j
                ),
            });
        }
        self.rows.push(FdRow {
            step: self.step_count,
            time_s: self.time_s,
            gap_m: self.z_top_m - self.z_bot_m,
            displacement_m: self.closure_m(),
            force_top_n: self.avg_top_n,
            force_bottom_n: self.avg_bot_n,
            kinetic_j: ke,
            strain_j: self.strain_j,
            broken_tension: self.n_tension,
            broken_shear: self.n_shear,
        });
        Ok(())
    }

    /// Run until failure, the closure limit or the step limit; `progress` is called at every
    /// recorded row.
    pub fn run(&mut self, mut progress: impl FnMut(&Progress)) -> Result<StopReason, DemError> {
        self.record()?;
        loop {
            if self.p.vtk_every > 0 && self.step_count % self.p.vtk_every == 0 {
                let fr = self.frame_now();
                self.frames.push(fr);
            }
            let t_before = self.time_s;
            self.step()?;
            // The monitor runs every step on the filtered force; rows only sample it, so the
            // peak and the failure step do not depend on `record_every`.
            let closure = self.closure_m();
            (self.avg_top_n, self.avg_bot_n) = self.force_filter.push(
                closure,
                self.time_s - t_before,
                self.force_top_n,
                self.force_bottom_n,
            );
            let f = 0.5 * (self.avg_top_n + self.avg_bot_n);
            if f > self.peak_force_n {
                self.peak_force_n = f;
                self.peak_closure_m = closure;
                self.peak_step = self.step_count;
            }
            if closure >= self.next_sample_closure_m {
                self.next_sample_closure_m =
                    closure + self.p.force_window_closure_ratio * self.gap0_m;
                self.monitor_samples.push(MonitorSample {
                    step: self.step_count,
                    force_top_n: self.avg_top_n,
                    force_bottom_n: self.avg_bot_n,
                    kinetic_j: self.kinetic_j(),
                    strain_j: self.strain_j,
                });
            }
            let at_record = self.step_count % self.p.record_every == 0;
            if at_record {
                self.record()?;
                progress(&Progress {
                    step: self.step_count,
                    closure_ratio: closure / self.gap0_m,
                    force_n: f,
                    peak_n: self.peak_force_n,
                    broken: self.n_tension + self.n_shear,
                });
            }
            // The failure rules (fragment graphs: costlier than a step) are evaluated once per
            // filter window of closure, a physical cadence independent of the output.
            let broken = self.n_tension + self.n_shear;
            if closure >= self.next_check_closure_m
                && self.drop_closure_m.is_none()
                && broken as f64
                    >= (MIN_BROKEN_FRACTION_FOR_FAILURE * self.n_deformable_bonds as f64).max(1.0)
                && closure > self.peak_closure_m
            {
                self.next_check_closure_m =
                    closure + self.p.force_window_closure_ratio * self.gap0_m;
                if self.p.split_largest_ratio > 0.0 && broken != self.split_checked_broken {
                    self.split_checked_broken = broken;
                    self.largest_fragment_ratio = self.largest_fragment_ratio_now();
                }
                // A drop with the grain still in one piece is a corner crushed at a platen
                // (load builds up again), not the splitting failure: the drop counts only
                // once the loose fragment graph holds two primary fragments.
                if f < self.p.drop_fraction * self.peak_force_n
                    && self.loose_primary_fragments_now() >= 2
                {
                    self.drop_closure_m = Some(closure);
                    self.failure_rule = Some(FailureRule::ForceDrop);
                } else if self.largest_fragment_ratio < self.p.split_largest_ratio {
                    self.drop_closure_m = Some(closure);
                    self.failure_rule = Some(FailureRule::Split);
                }
            }
            let reason = if self
                .drop_closure_m
                .is_some_and(|c| closure >= c + self.p.post_drop_closure_ratio * self.gap0_m)
            {
                Some(StopReason::Failure)
            } else if closure >= self.p.max_closure_ratio * self.gap0_m {
                Some(StopReason::MaxClosure)
            } else if self.step_count >= self.p.max_steps {
                Some(StopReason::MaxSteps)
            } else {
                None
            };
            if let Some(r) = reason {
                if !at_record {
                    self.record()?;
                }
                // The time series runs to the end of the run.
                if self.p.vtk_every > 0
                    && self.frames.last().is_none_or(|f| f.step != self.step_count)
                {
                    let fr = self.frame_now();
                    self.frames.push(fr);
                }
                return Ok(r);
            }
        }
    }

    /// Volumes of the fragments of the strict (or, with `loose`, the loose) intact-bond graph,
    /// as fractions of the grain volume; rigid links count as intact bonds that never break.
    fn fragment_volume_ratios(&self, loose: bool) -> Vec<f64> {
        let n = self.bodies.len();
        let label = crate::fragments::components(n, self.intact_edges(loose));
        let mut vol = vec![0.0f64; n];
        for (i, &l) in label.iter().enumerate() {
            vol[l] += self.model.blocks[i].volume_m3;
        }
        let total: f64 = vol.iter().sum();
        if total > 0.0 {
            vol.iter().map(|v| v / total).filter(|&r| r > 0.0).collect()
        } else {
            vec![1.0]
        }
    }

    /// Share of the grain volume in the largest fragment of the strict intact-bond graph.
    fn largest_fragment_ratio_now(&self) -> f64 {
        self.fragment_volume_ratios(false)
            .into_iter()
            .fold(0.0, f64::max)
    }

    /// Number of primary fragments of the loose intact-bond graph.
    fn loose_primary_fragments_now(&self) -> usize {
        self.fragment_volume_ratios(true)
            .into_iter()
            .filter(|&r| r >= self.p.primary_fragment_ratio)
            .count()
    }

    /// Closure at which the drop below `drop_fraction` of the peak was seen.
    pub fn drop_closure_m(&self) -> Option<f64> {
        self.drop_closure_m
    }

    /// Quasi-static figures before the peak (see [`QuasiStatic`]), from the monitor's samples
    /// (one per filter window of closure), not from the output rows.
    pub fn quasi_static(&self) -> QuasiStatic {
        let mut q = QuasiStatic::default();
        for r in self
            .monitor_samples
            .iter()
            .filter(|r| r.step <= self.peak_step)
        {
            let mean = 0.5 * (r.force_top_n + r.force_bottom_n);
            if mean < 0.2 * self.peak_force_n || mean <= 0.0 {
                continue;
            }
            q.max_force_mismatch = q
                .max_force_mismatch
                .max((r.force_top_n - r.force_bottom_n).abs() / mean);
            if r.strain_j > 0.0 {
                q.max_kinetic_strain_ratio =
                    q.max_kinetic_strain_ratio.max(r.kinetic_j / r.strain_j);
            }
        }
        q
    }

    /// Intact bonds as block pairs; with `loose`, the edges of
    /// [`crate::fragments::loose_edges`]: intact bonds that carry less than `loose_bond_ratio`
    /// of their strengths at the last step *and* join two blocks on a fracture surface are
    /// left out (halves that only hang together by unloaded bridges after the split count as
    /// separate, while a fragment at rest stays whole).
    pub fn intact_edges(&self, loose: bool) -> Vec<(usize, usize)> {
        let edges: Vec<(usize, usize)> = self
            .model
            .bonds
            .iter()
            .map(|b| (b.a as usize, b.b as usize))
            .collect();
        let intact: Vec<bool> = self.bond_state.iter().map(|s| s.intact).collect();
        if !loose {
            return edges
                .into_iter()
                .zip(&intact)
                .filter(|(_, &i)| i)
                .map(|(e, _)| e)
                .collect();
        }
        let r = self.p.loose_bond_ratio;
        // Stresses in the final poses.
        let rot: Vec<DMat3> = self.bodies.iter().map(|b| DMat3::from_quat(b.q)).collect();
        let loaded: Vec<bool> = (0..self.model.bonds.len())
            .map(|k| {
                let b = &self.model.bonds[k];
                if !intact[k] || b.rigid {
                    return false;
                }
                let (ia, ib) = (b.a as usize, b.b as usize);
                let [sigma, tau] = self.bond_table.stress(
                    k,
                    &self.bodies[ia],
                    &self.bodies[ib],
                    &rot[ia],
                    &rot[ib],
                );
                sigma.abs() >= r * b.strength.tensile_pa || tau >= r * b.strength.cohesion_pa
            })
            .collect();
        let rigid: Vec<bool> = self.model.bonds.iter().map(|b| b.rigid).collect();
        crate::fragments::loose_edges(self.bodies.len(), &edges, &intact, &loaded, &rigid)
    }

    /// Run the scalar reference paths of the bond and integration kernels instead of their
    /// AVX2 lanes (`on = false`), or the lanes where the CPU has AVX2 (`on = true`, the
    /// default). The results are the same bit for bit either way; this exists to check that.
    pub fn use_vector_kernels(&mut self, on: bool) {
        self.avx2 = crate::cpu::Avx2::detect().filter(|_| on);
    }

    /// The state at this step as a ParaView frame (poses, fragments, bond states and
    /// stresses, platens).
    pub fn frame_now(&self) -> Frame {
        let (pos, rot) = self.poses();
        let fragment = crate::fragments::components(self.bodies.len(), self.intact_edges(false))
            .into_iter()
            .map(|l| l as u32)
            .collect();
        let mut bond_state = vec![0u8; self.model.bonds.len()];
        for e in &self.breaks {
            bond_state[e.bond] = match e.mode {
                BreakMode::Tension => 1,
                BreakMode::Shear => 2,
            };
        }
        let rm: Vec<DMat3> = rot.iter().map(|q| DMat3::from_quat(*q)).collect();
        let (mut sigma, mut tau) = (vec![0.0; bond_state.len()], vec![0.0; bond_state.len()]);
        for (k, b) in self.model.bonds.iter().enumerate() {
            if self.bond_state[k].intact && !b.rigid {
                let (ia, ib) = (b.a as usize, b.b as usize);
                [sigma[k], tau[k]] =
                    self.bond_table
                        .stress(k, &self.bodies[ia], &self.bodies[ib], &rm[ia], &rm[ib]);
            }
        }
        Frame {
            step: self.step_count,
            time_s: self.time_s,
            pos,
            rot,
            fragment,
            bond_state,
            bond_sigma_pa: sigma,
            bond_tau_pa: tau,
            z_top_m: self.z_top_m,
            z_bot_m: self.z_bot_m,
            force_top_n: self.avg_top_n,
            force_bottom_n: self.avg_bot_n,
        }
    }

    /// Intact bonds as `(block a, block b, bond index)`.
    pub fn intact_bond_indices(&self) -> Vec<(usize, usize, usize)> {
        self.model
            .bonds
            .iter()
            .zip(&self.bond_state)
            .enumerate()
            .filter(|(_, (_, s))| s.intact)
            .map(|(k, (b, _))| (b.a as usize, b.b as usize, k))
            .collect()
    }

    /// Current block positions and orientations.
    pub fn poses(&self) -> (Vec<DVec3>, Vec<DQuat>) {
        (
            self.bodies.iter().map(|b| b.x).collect(),
            self.bodies.iter().map(|b| b.q).collect(),
        )
    }

    /// Number of unbonded contact pairs in the Verlet list.
    pub fn n_near_pairs(&self) -> usize {
        self.near.len()
    }
}
