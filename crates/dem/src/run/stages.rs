//! The stages of one [`Crusher::step`], in the order they run (module docs of `run`).
//!
//! Invariant: every stage reads the state the previous ones left and the forces are summed in
//! one fixed order (bonds, contacts, platens, each in index order), so a step is the same bit
//! for bit whatever the thread count; moving code between stages must keep that order.

use super::*;
use crate::bonds::BondForces;

/// The contacts a step evaluates, chosen before the narrow phase (scratch, rebuilt per step).
pub(super) struct Candidates {
    /// Blocks whose world shape is refreshed this step (their contact geometry is recomputed).
    pub involved: Vec<bool>,
    /// Verlet pairs that may touch this step (indices into `near`).
    pub awake: Vec<usize>,
    /// Blocks reaching above the top platen / below the bottom one.
    pub near_top: Vec<usize>,
    pub near_bot: Vec<usize>,
}

/// What the narrow phase found for one awake pair.
struct PairOutcome {
    k: usize,
    eval: PairEval,
    /// Shear force history after this step.
    fs: DVec3,
    /// The pair sleeps until its path sum exceeds this (0: awake).
    wake_path: f64,
    geom: Option<ContactGeom>,
    geom_path: f64,
}

/// One block's contact with a platen this step.
pub(super) struct PlatenHit {
    pub block: usize,
    pub force: DVec3,
    pub moment: DVec3,
    pub normal_n: f64,
    pub energy_j: f64,
    /// Shear force history after this step.
    pub shear: DVec3,
    /// Contact geometry and the path sum it was computed at.
    pub cache: Option<(ContactGeom, f64)>,
}

/// The platen contacts of a step.
pub(super) struct PlatenHits {
    pub top: Vec<PlatenHit>,
    pub bot: Vec<PlatenHit>,
}

pub(super) fn ramp_position(t: f64, v: f64, t_ramp: f64) -> f64 {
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

pub(super) fn ramp_velocity(t: f64, v: f64, t_ramp: f64) -> f64 {
    if t_ramp <= 0.0 || t >= t_ramp {
        v
    } else {
        v * 0.5 * (1.0 - (std::f64::consts::PI * t / t_ramp).cos())
    }
}

impl Crusher {
    /// Platen travel so far (each platen), m.
    pub(super) fn platen_travel_m(&self) -> f64 {
        ramp_position(self.time_s, self.p.platen_velocity_m_s, self.p.ramp_time_s)
    }

    /// Platen speed now (each platen), m/s; 0 with the platens off.
    fn platen_speed_m_s(&self) -> f64 {
        if self.platens_enabled {
            ramp_velocity(self.time_s, self.p.platen_velocity_m_s, self.p.ramp_time_s)
        } else {
            0.0
        }
    }

    /// Geometry older than this much travel (m) is recomputed exactly.
    fn refresh_m(&self) -> f64 {
        0.01 * self.margin_m
    }

    /// The time step of this cycle: the automatic step from the current contacts, unless the
    /// caller fixed `dt_s`.
    pub(super) fn choose_timestep(&mut self) -> f64 {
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
        self.dt_s
    }

    /// Stage 1, bonds (parallel): forces, moments and break decisions of every live bond;
    /// nothing shared is written.
    pub(super) fn evaluate_bonds(&mut self) {
        let mu = self.p.friction;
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
        // Four bonds at a time in lanes (`bonds::lanes`, bit for bit the scalar `eval`).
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

    /// Stage 2a, wake: the unbonded pairs that may touch and the platen candidates. A pair
    /// last seen apart by a gap g sleeps until its blocks may have moved by max(g, refresh)
    /// in total. The floor matters for pairs that touch without overlapping (unbonded Voronoi
    /// neighbours: gap 0), which would otherwise be clipped exactly every step. A contact
    /// that starts while a pair sleeps is found at most `refresh` of block travel late, the
    /// same tolerance with which the geometry of existing contacts is refreshed
    /// (crates/dem/README.md has the effect on the results).
    pub(super) fn wake(&mut self, travel: f64) -> Candidates {
        let n = self.bodies.len();
        let refresh = self.refresh_m();
        let mut involved = vec![false; n];
        let mut awake = Vec::with_capacity(self.near.len());
        for (k, q) in self.near.iter_mut().enumerate() {
            let path = self.path_m[q.a as usize] + self.path_m[q.b as usize];
            self.near_eval[k] = PairEval::default();
            if path >= q.wake_path {
                awake.push(k);
                if q.geom.is_none() || path - q.geom_path > refresh {
                    involved[q.a as usize] = true;
                    involved[q.b as usize] = true;
                    self.counters.exact_pair_evals += 1;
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
        self.counters.pair_evals += awake.len() as u64;
        self.counters.platen_evals += (near_top.len() + near_bot.len()) as u64;
        Candidates {
            involved,
            awake,
            near_top,
            near_bot,
        }
    }

    /// Stage 2b: world shapes of the blocks whose contact geometry is refreshed this step,
    /// updated in place (no allocation).
    pub(super) fn refresh_world_shapes(&mut self, involved: &[bool]) {
        let bodies = &self.bodies;
        let blocks = &self.model.blocks;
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

    /// Stage 2c, narrow phase (parallel): exact overlap (or the incremental update between
    /// refreshes) and the linear contact law of every awake pair; results written back in
    /// pair order.
    pub(super) fn narrow_phase(&mut self, awake: &[usize], dt: f64) {
        let mu = self.p.friction;
        let refresh = self.refresh_m();
        let bodies = &self.bodies;
        let shapes = &self.world;
        let near = &self.near;
        let path = &self.path_m;
        // Parallel regions are few and coarse: a step is ~0.5 ms of work, and rayon's
        // fork-join cost per region is of the order of the work of a small one.
        let out: Vec<PairOutcome> = awake
            .par_iter()
            .with_min_len(64)
            .map(|&k| {
                let q = &near[k];
                let (a, b) = (q.a as usize, q.b as usize);
                let (ba, bb) = (&bodies[a], &bodies[b]);
                let psum = path[a] + path[b];
                let apart =
                    |wake_path: f64, geom: Option<ContactGeom>, geom_path: f64| PairOutcome {
                        k,
                        eval: PairEval::default(),
                        fs: DVec3::ZERO,
                        wake_path,
                        geom,
                        geom_path,
                    };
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
                            Proximity::Touching(g) => (g, psum),
                            // Not in contact: sleep until the blocks may have moved by the
                            // gap, and at least by the geometry refresh distance (see `wake`).
                            Proximity::Apart { gap_m } => {
                                return apart(psum + gap_m.max(refresh), None, 0.0)
                            }
                        }
                    }
                };
                if g.overlap_m <= 0.0 {
                    return apart(0.0, Some(g), gpath);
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
                PairOutcome {
                    k,
                    eval: PairEval {
                        fb: f,
                        tb: (g.point - bb.x).cross(f),
                        fa: -f,
                        ta: -(g.point - ba.x).cross(f),
                        energy: o.energy_j,
                    },
                    fs: o.f_s,
                    wake_path: 0.0,
                    geom: Some(g),
                    geom_path: gpath,
                }
            })
            .collect();
        for o in out {
            self.near_eval[o.k] = o.eval;
            let q = &mut self.near[o.k];
            q.fs = o.fs;
            q.wake_path = o.wake_path;
            q.geom = o.geom;
            q.geom_path = o.geom_path;
        }
    }

    /// Stage 3, platens (parallel): exact half-space overlap, refreshed like the block pairs;
    /// in between the overlap advances with the approach speed of block point and platen.
    /// The contact caches keep only this step's contacts.
    pub(super) fn platen_contacts(&mut self, c: &Candidates, travel: f64, dt: f64) -> PlatenHits {
        let top = self.platen_side(&c.near_top, true, travel, dt);
        let bot = self.platen_side(&c.near_bot, false, travel, dt);
        for &i in &self.platen_touch {
            self.geom_top[i] = None;
            self.geom_bot[i] = None;
            self.fs_top[i] = DVec3::ZERO;
            self.fs_bot[i] = DVec3::ZERO;
        }
        for t in &top {
            self.geom_top[t.block] = t.cache;
        }
        for t in &bot {
            self.geom_bot[t.block] = t.cache;
        }
        self.platen_touch.clear();
        self.platen_touch.extend(
            top.iter()
                .map(|t| t.block)
                .chain(bot.iter().map(|t| t.block)),
        );
        self.platen_touch.sort_unstable();
        self.platen_touch.dedup();
        PlatenHits { top, bot }
    }

    fn platen_side(&self, list: &[usize], top: bool, travel: f64, dt: f64) -> Vec<PlatenHit> {
        let mu = self.p.friction;
        let refresh = self.refresh_m();
        let v_pl = self.platen_speed_m_s();
        let (fs_hist, cache) = if top {
            (&self.fs_top, &self.geom_top)
        } else {
            (&self.fs_bot, &self.geom_bot)
        };
        let (nrm, d) = if top {
            (DVec3::Z, self.z_top_m)
        } else {
            (-DVec3::Z, -self.z_bot_m)
        };
        list.par_iter()
            .with_min_len(32)
            .filter_map(|&i| {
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
                Some(PlatenHit {
                    block: i,
                    force: f,
                    moment: (g.point - b.x).cross(f),
                    normal_n: o.f_n,
                    energy_j: o.energy_j,
                    shear: o.f_s,
                    cache: Some((g, gp)),
                })
            })
            .collect()
    }

    /// Stage 4, accumulate: forces and moments per block in the fixed order bonds, contacts,
    /// platens (each in index order), gravity last; platen forces and strain energy of the
    /// step.
    pub(super) fn accumulate(&mut self, hits: &PlatenHits, n_awake: usize) {
        for f in self.forces.iter_mut() {
            *f = DVec3::ZERO;
        }
        for t in self.torques.iter_mut() {
            *t = DVec3::ZERO;
        }
        let mut strain = 0.0;
        // A scatter in bond order (a per-body gather of the same sums reads the output blocks
        // out of order). Bonds come in runs of one block A (they are numbered by block): A's
        // sums stay in registers over its run, the same additions in the same order.
        let (mut cur, mut f_cur, mut t_cur) = (usize::MAX, DVec3::ZERO, DVec3::ZERO);
        for (k, b) in self.bond_table.hot.iter().enumerate() {
            let o = BondForces::get(&self.bond_out[LANE_OUT * (k / 4)..], k % 4);
            let a = b.a as usize;
            if a != cur {
                if cur != usize::MAX {
                    (self.forces[cur], self.torques[cur]) = (f_cur, t_cur);
                }
                (cur, f_cur, t_cur) = (a, self.forces[a], self.torques[a]);
            }
            // The force on A is minus that on B (`x + (-y)` and `x - y` are the same IEEE
            // operation).
            f_cur -= o.fb;
            t_cur += o.ta;
            // b != a = cur: B's entry is not the one held in registers.
            self.forces[b.b as usize] += o.fb;
            self.torques[b.b as usize] += o.tb;
            strain += o.energy;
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
        for h in &hits.top {
            self.forces[h.block] += h.force;
            self.torques[h.block] += h.moment;
            self.fs_top[h.block] = h.shear;
            ft += h.normal_n;
            strain += h.energy_j;
        }
        for h in &hits.bot {
            self.forces[h.block] += h.force;
            self.torques[h.block] += h.moment;
            self.fs_bot[h.block] = h.shear;
            fb += h.normal_n;
            strain += h.energy_j;
        }
        if self.p.gravity_m_s2 > 0.0 {
            for (i, b) in self.bodies.iter().enumerate() {
                self.forces[i].z -= b.mass_kg * self.p.gravity_m_s2;
            }
        }
        self.force_top_n = ft;
        self.force_bottom_n = fb;
        self.strain_j = strain;
        self.counters.interaction_updates +=
            (self.n_live_bonds + n_awake + hits.top.len() + hits.bot.len()) as u64;
    }

    /// Stage 5, breaks: the bond events of stage 1 applied in bond order (breaks logged,
    /// released bonds handed to the geometric contact detection). Returns whether a pair
    /// joined the Verlet list.
    pub(super) fn apply_bond_events(&mut self) -> bool {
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
                    self.recorder.breaks.push(BreakEvent {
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
        released
    }

    /// Stage 6, integrate: local damping and the leapfrog update of every free block and
    /// rigid group (members follow their group), then each block's travel bound.
    pub(super) fn integrate(&mut self, dt: f64) {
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
    }

    /// Stage 7, clock: platen work of the step, time, step count and platen positions.
    pub(super) fn advance_platens(&mut self, dt: f64) {
        let v_now = self.platen_speed_m_s();
        self.work_j += (self.force_top_n + self.force_bottom_n) * v_now * dt;
        self.time_s += dt;
        self.step_count += 1;
        if self.platens_enabled {
            let s = self.platen_travel_m();
            self.z_top_m = self.z_top0_m - s;
            self.z_bot_m = self.z_bot0_m + s;
        }
    }

    /// Stage 8, Verlet refresh: released pairs sorted in, and the list rebuilt when some block
    /// has moved more than half the margin.
    pub(super) fn refresh_verlet(&mut self, released: bool) {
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
    }
}
