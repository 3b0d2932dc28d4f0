//! Setting a crush up: bodies, rigid groups, platens and the time-step analysis (the
//! critical step of the bonded assembly and, every step, with the platen contacts).

use super::*;

/// Upper bound on the largest eigenvalue (rad^2/s^2) of a body's 6 x 6 stiffness block from
/// its translational and rotational limits `1 / omega` (`body_limits`).
fn platen_lambda(l: [f64; 2]) -> f64 {
    let sq = |t: f64| if t.is_finite() { 1.0 / (t * t) } else { 0.0 };
    sq(l[0]) + sq(l[1])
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

/// The time-step analysis of a model: the bond-only stiffness of each rigid body, the
/// per-block limits with a platen anywhere on the block, and the critical step of the bonded
/// assembly (its leapfrog limit `2 / omega_max` from power iteration, with the platens' worst
/// case added for `dt_crit`; PFC's per-body bound where no bond joins two bodies).
pub(super) struct TimestepAnalysis {
    pub body_k: Vec<BodyStiffness>,
    pub dt_block: Vec<[f64; 2]>,
    pub lambda_bonds: f64,
    pub lambda_iters: usize,
    pub dt_crit: f64,
    pub dt_bonds_crit: f64,
}

fn timestep_analysis(
    model: &BlockModel,
    p: &Params,
    kn_wall: &[f64],
    group_of: &[u32],
    groups: &[RigidGroup],
) -> Result<TimestepAnalysis, DemError> {
    let n = model.blocks.len();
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
    Ok(TimestepAnalysis {
        body_k,
        dt_block,
        lambda_bonds,
        lambda_iters,
        dt_crit,
        dt_bonds_crit,
    })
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
        let TimestepAnalysis {
            body_k,
            dt_block,
            lambda_bonds,
            lambda_iters,
            dt_crit,
            dt_bonds_crit,
        } = timestep_analysis(&model, &p, &kn_wall, &group_of, &groups)?;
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
            monitor: FailureMonitor::new(p.force_window_closure_ratio * (z_top - z_bot)),
            strain_j: 0.0,
            work_j: 0.0,
            n_tension: 0,
            n_shear: 0,
            counters: StepCounters::default(),
            platens_enabled: true,
            recorder: Recorder::default(),
            bodies,
            model,
            p,
        };
        c.rebuild_near();
        Ok(c)
    }

    /// Time step for the coming step: `timestep_safety` times the leapfrog limit `2 / omega`
    /// of the assembly with the platen contacts of the last step (as PFC computes the step
    /// from the current contacts). `omega^2 <= lambda_bonds + lambda_platen` (Weyl's
    /// inequality: the platen springs add a positive semi-definite, block-diagonal term), and
    /// the platen term of a body is bounded by the sum of its translational and rotational
    /// eigenvalues (a positive semi-definite 6 x 6 block's largest eigenvalue is at most the
    /// sum of its diagonal blocks'). Each contact is a spring (kn_wall, kn_wall /
    /// wall_stiffness_ratio) at its contact point, brought into the body's initial frame.
    /// Unbonded block-block contacts are left out: they replace broken bonds of
    /// about the same stiffness, and the broken bonds stay in `lambda_bonds` (which only
    /// falls as bonds break). Without bonds between bodies (`lambda_bonds` = 0) the step is
    /// PFC's per-body bound.
    pub(super) fn auto_timestep(&self) -> f64 {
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
}
