//! The crusher: two platens close on the bonded-block grain until it fails.
//!
//! One [`Crusher::step`] is the algorithm of a PFC cycle, one stage method each (`stages.rs`):
//!
//! 1. bonds (parallel): total-form kinematics of each bond in block A's frame, linear parallel
//!    bond + linear part; breakage is *decided* here, nothing shared is written;
//! 2. unbonded contacts: the awake pairs of the Verlet list (`wake`), world shapes of the
//!    blocks whose geometry is refreshed, exact-overlap narrow phase and linear law (parallel);
//! 3. platens (parallel): half-space contacts with the blocks near them;
//! 4. forces summed per block in a fixed order (bonds, contacts, platens, each in index order),
//!    so the result does not depend on the number of threads;
//! 5. breakage applied (bond order), break events logged;
//! 6. local damping and leapfrog update of every block;
//! 7. platens moved; 8. Verlet list refreshed when some block has moved more than half the
//!    margin.
//!
//! Files: the state and the step here; `setup.rs` (building a crush, the time-step analysis),
//! `stages.rs`, `verlet.rs`, `monitor.rs` (the run loop, failure rules, rows), `inspect.rs`
//! (fragment graphs, frames).
//!
//! Platens: each platen moves at `platen_velocity_m_s` towards the other (the paper's 0.04 m/s
//! is taken per platen, so the gap closes at twice that), after a half-cosine velocity ramp of
//! `ramp_time_s`. The platen force reported is the compressive force on each platen.
//!
//! A broken bond keeps its contact frame glued to both blocks and acts as a linear frictional
//! contact there (PFC: the contact continues with its linear part), until the blocks have moved
//! apart or slid/rotated by more than 5 % of the bond length / 0.05 rad; it is then handed to
//! the geometric contact detection like any never-bonded pair.

use crate::bonds::lanes::Lanes;
pub use crate::bonds::BondState;
use crate::bonds::{event, BondTable, LANE_HIST, LANE_OUT};
use crate::contact::broad::sweep_and_prune;
use crate::contact::narrow::{contact_or_gap, half_space, sat_axis, ContactGeom, Proximity};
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
    /// Step.
    pub step: u64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Platen gap (m).
    pub gap_m: f64,
    /// Platen closure since the start (m).
    pub displacement_m: f64,
    /// Force on the top platen (N).
    pub force_top_n: f64,
    /// Force on the bottom platen (N).
    pub force_bottom_n: f64,
    /// Kinetic energy of the blocks (J).
    pub kinetic_j: f64,
    /// Elastic energy in bonds and contacts (J).
    pub strain_j: f64,
    /// Bonds broken in tension so far.
    pub broken_tension: usize,
    /// Bonds broken in shear so far.
    pub broken_shear: usize,
}

/// One bond failure.
#[derive(Clone, Debug, Serialize)]
pub struct BreakEvent {
    /// Step of the failure.
    pub step: u64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Bond index.
    pub bond: usize,
    /// First block.
    pub block_a: u32,
    /// Second block.
    pub block_b: u32,
    /// Tension or shear.
    pub mode: BreakMode,
    /// Bond centroid x (m).
    pub x_m: f64,
    /// Bond centroid y (m).
    pub y_m: f64,
    /// Bond centroid z (m).
    pub z_m: f64,
    /// Normal stress at failure (Pa).
    pub sigma_pa: f64,
    /// Shear stress at failure (Pa).
    pub tau_pa: f64,
}

/// Block poses at one recorded instant (ParaView time series).
#[derive(Clone, Debug)]
pub struct Frame {
    /// Step.
    pub step: u64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Block centroids (m).
    pub pos: Vec<DVec3>,
    /// Block orientations (body -> world).
    pub rot: Vec<DQuat>,
    /// Fragment of each block at this step: components of the intact-bond graph, numbered
    /// in the order of their smallest block (stable from frame to frame).
    pub fragment: Vec<u32>,
    /// Per bond: 0 intact, 1 broken in tension, 2 broken in shear.
    pub bond_state: Vec<u8>,
    /// Per bond: normal (with bending) and shear (with twist) stress of the intact bonds in
    /// this pose (Pa); 0 for broken ones and rigid links.
    pub bond_sigma_pa: Vec<f64>,
    /// Shear stress (with twist) of the intact bonds (Pa).
    pub bond_tau_pa: Vec<f64>,
    /// Top platen height (m).
    pub z_top_m: f64,
    /// Bottom platen height (m).
    pub z_bot_m: f64,
    /// Filtered platen forces (N).
    pub force_top_n: f64,
    /// Filtered force on the bottom platen (N).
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
    /// The step limit `max_steps` was reached.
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
    /// Step.
    pub step: u64,
    /// Closure over the maximum closure.
    pub closure_ratio: f64,
    /// Mean platen force (N).
    pub force_n: f64,
    /// Peak force so far (N).
    pub peak_n: f64,
    /// Bonds broken so far.
    pub broken: usize,
}

/// Work counters of a run (for speed figures; never part of the results).
#[derive(Clone, Debug, Default, Serialize)]
pub struct StepCounters {
    /// Verlet list rebuilds.
    pub rebuilds: u64,
    /// Narrow-phase evaluations of unbonded pairs and of platen contacts.
    pub pair_evals: u64,
    /// Exact narrow-phase evaluations (separating axes + clipping) of unbonded pairs; the other
    /// awake pairs are advanced incrementally.
    pub exact_pair_evals: u64,
    /// Evaluations of block-platen contacts.
    pub platen_evals: u64,
    /// Interaction evaluations (bonds + contacts + platen contacts).
    pub interaction_updates: u64,
    /// Wall time spent in each stage of `step`, s (varies from run to run).
    pub stage_seconds: StageSeconds,
}

/// Cumulative wall time of each stage of [`Crusher::step`], s.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StageSeconds {
    /// Choosing the time step.
    pub timestep: f64,
    /// Bond forces.
    pub bonds: f64,
    /// Finding the pairs to evaluate.
    pub wake: f64,
    /// Refreshing world-frame block shapes.
    pub world_shapes: f64,
    /// Block-block contacts.
    pub narrow_phase: f64,
    /// Block-platen contacts.
    pub platens: f64,
    /// Summing forces and torques per body.
    pub accumulate: f64,
    /// Applying bond failures.
    pub breaks: f64,
    /// Advancing the bodies.
    pub integrate: f64,
    /// Moving the platens.
    pub platen_motion: f64,
    /// Refreshing the Verlet list.
    pub verlet: f64,
}

/// Lap timer of the stages: each `lap` adds the time since the previous one to a stage.
struct StageClock(std::time::Instant);

impl StageClock {
    fn lap(&mut self, stage: &mut f64) {
        let now = std::time::Instant::now();
        *stage += (now - self.0).as_secs_f64();
        self.0 = now;
    }
}

/// The crusher state (see module docs).
pub struct Crusher {
    /// The block model being crushed.
    pub model: BlockModel,
    /// The parameters.
    pub p: Params,
    /// Pose and velocity of every block (members of a rigid group included, kept in step with
    /// their group).
    pub bodies: Vec<Body>,
    /// Intact / released state of each bond.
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
    /// (`bonds::LANE_HIST`, `LANE_OUT`), event bits per bond (`bonds::event`).
    bond_hist: Vec<f64>,
    bond_out: Vec<f64>,
    bond_events: Vec<u8>,
    /// Normal and shear stress of each bond when it failed (Pa).
    bond_stress: Vec<[f64; 2]>,
    /// Where the CPU has AVX2 (and `use_vector_kernels` left it on): the vector lanes run.
    avx2: Option<crate::cpu::Avx2>,
    /// Block poses by field for the vector bond evaluation, refreshed every step.
    body_soa: crate::bonds::lanes::BodySoa,
    near: Vec<NearPair>,
    near_eval: Vec<PairEval>,
    bond_pairs: HashSet<(u32, u32)>,
    verlet_x: Vec<DVec3>,
    verlet_q: Vec<DQuat>,
    /// Verlet margin (m).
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
    /// Top platen height (m).
    pub z_top_m: f64,
    /// Bottom platen height (m).
    pub z_bot_m: f64,
    /// Initial top platen height (m).
    pub z_top0_m: f64,
    /// Initial bottom platen height (m).
    pub z_bot0_m: f64,
    /// Initial platen gap (m): the d of sigma_f.
    pub gap0_m: f64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Steps done.
    pub step_count: u64,
    /// Time step of the last step (s).
    pub dt_s: f64,
    /// Critical step with a platen contact on every block (s).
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
    /// Power iterations behind `lambda_bonds`.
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
    /// Force on the top platen this step (N).
    pub force_top_n: f64,
    /// Force on the bottom platen this step (N).
    pub force_bottom_n: f64,
    /// The failure monitor: filtered platen forces, the peak, the failure rules.
    pub monitor: FailureMonitor,
    /// Elastic energy in bonds and contacts (J).
    pub strain_j: f64,
    /// Work done by the platens (J).
    pub work_j: f64,
    /// Bonds broken in tension.
    pub n_tension: usize,
    /// Bonds broken in shear.
    pub n_shear: usize,
    /// Work done and wall time per stage so far (speed figures; not part of the results).
    pub counters: StepCounters,
    /// Platens move and act (off in analytic tests of the bonds alone).
    pub platens_enabled: bool,
    /// What the run records for its outputs (rows, breaks, frames).
    pub recorder: Recorder,
}

mod inspect;
mod monitor;
mod setup;
mod stages;
mod verlet;

pub use monitor::{FailureMonitor, QuasiStatic, Recorder};

impl Crusher {
    /// Platen closure so far (m).
    pub fn closure_m(&self) -> f64 {
        self.gap0_m - (self.z_top_m - self.z_bot_m)
    }

    /// Mean of the two platen forces (N).
    pub fn platen_force_n(&self) -> f64 {
        0.5 * (self.force_top_n + self.force_bottom_n)
    }

    /// Kinetic energy of the blocks (J).
    pub fn kinetic_j(&self) -> f64 {
        self.bodies.iter().map(|b| b.kinetic()).sum()
    }

    /// One cycle (see module docs).
    pub fn step(&mut self) -> Result<(), DemError> {
        let mut clock = StageClock(std::time::Instant::now());
        let dt = self.choose_timestep();
        clock.lap(&mut self.counters.stage_seconds.timestep);
        self.evaluate_bonds();
        clock.lap(&mut self.counters.stage_seconds.bonds);
        let travel = self.platen_travel_m();
        let candidates = self.wake(travel);
        clock.lap(&mut self.counters.stage_seconds.wake);
        self.refresh_world_shapes(&candidates.involved);
        clock.lap(&mut self.counters.stage_seconds.world_shapes);
        self.narrow_phase(&candidates.awake, dt);
        clock.lap(&mut self.counters.stage_seconds.narrow_phase);
        let platen_hits = self.platen_contacts(&candidates, travel, dt);
        clock.lap(&mut self.counters.stage_seconds.platens);
        self.accumulate(&platen_hits, candidates.awake.len());
        clock.lap(&mut self.counters.stage_seconds.accumulate);
        let released = self.apply_bond_events();
        clock.lap(&mut self.counters.stage_seconds.breaks);
        self.integrate(dt);
        clock.lap(&mut self.counters.stage_seconds.integrate);
        self.advance_platens(dt);
        clock.lap(&mut self.counters.stage_seconds.platen_motion);
        self.refresh_verlet(released);
        clock.lap(&mut self.counters.stage_seconds.verlet);
        Ok(())
    }
}
