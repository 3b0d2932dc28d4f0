//! Analytic tests of the bonded-block dynamics (design note `dem.md`, "Analytic tests").

use glam::DVec3;
use grainbreak_dem::geometry::cut::Piece;
use grainbreak_dem::geometry::polyhedron::{ConvexPolyhedron, FaceTag};
use grainbreak_dem::law::parallel_bond::BreakMode;
use grainbreak_dem::model::{assemble, BlockModel};
use grainbreak_dem::run::Crusher;
use grainbreak_dem::Params;

/// A column of `n` cubes of side `a` stacked along `axis` (0 = x, 2 = z), bonded face to face.
fn column(n: usize, a: f64, axis: usize, p: &Params) -> BlockModel {
    let mut pieces = Vec::new();
    for i in 0..n {
        let mut lo = DVec3::splat(-0.5 * a);
        let mut hi = DVec3::splat(0.5 * a);
        lo[axis] = i as f64 * a - 0.5 * n as f64 * a;
        hi[axis] = lo[axis] + a;
        let mut poly = ConvexPolyhedron::from_box(lo, hi, FaceTag::Surface);
        for f in &mut poly.faces {
            if f.normal[axis] > 0.5 && i + 1 < n {
                f.tag = FaceTag::Bisector {
                    lo: i as u32,
                    hi: i as u32 + 1,
                };
            }
            if f.normal[axis] < -0.5 && i > 0 {
                f.tag = FaceTag::Bisector {
                    lo: i as u32 - 1,
                    hi: i as u32,
                };
            }
        }
        pieces.push(Piece {
            poly,
            cell: i as u32,
        });
    }
    assemble(&pieces, p)
}

fn quiet_params() -> Params {
    Params {
        local_damping: 0.0,
        // Negligible linear part so that the bond alone sets the stiffness.
        // The smallest modulus Params::validate accepts: 1.9e9 / 1e3 leaves the linear part
        // under 1e-6 of the bond stiffness.
        block_modulus_pa: 1e3,
        ..Params::default()
    }
}

#[test]
fn two_blocks_in_tension_break_at_bond_strength() {
    let a = 1e-4;
    let p = quiet_params();
    let m = column(2, a, 0, &p);
    assert_eq!(m.bonds.len(), 1);
    let area = m.bonds[0].section.area_m2;
    assert!((area - a * a).abs() < 1e-18);
    let mut c = Crusher::new(m, p).unwrap();
    c.platens_enabled = false;
    // Pull the blocks apart slowly (well below the wave speed) and watch the bond force.
    let v = 1e-3;
    c.bodies[0].v = DVec3::new(-v, 0.0, 0.0);
    c.bodies[1].v = DVec3::new(v, 0.0, 0.0);
    let x0 = [c.bodies[0].x, c.bodies[1].x];
    let mut steps = 0;
    while c.recorder.breaks.is_empty() && steps < 2_000_000 {
        // Displacement control: impose the positions of both blocks before each step.
        let s = v * c.time_s;
        c.bodies[0].x = x0[0] - DVec3::X * s;
        c.bodies[1].x = x0[1] + DVec3::X * s;
        c.step().unwrap();
        steps += 1;
    }
    assert_eq!(
        c.recorder.breaks.len(),
        1,
        "bond must break: x {:?} strain {} dt {}",
        c.bodies[1].x - c.bodies[0].x,
        c.strain_j,
        c.dt_s
    );
    let e = &c.recorder.breaks[0];
    assert_eq!(e.mode, BreakMode::Tension);
    // sigma at break = sigma_c within one step's load increment.
    let rel = (e.sigma_pa - 29e6) / 29e6;
    assert!(
        (0.0..1e-3).contains(&rel),
        "sigma at break {} Pa",
        e.sigma_pa
    );
    // After the break there is no tensile force left: at the same opening the energy is 0.
    let s = v * c.time_s;
    c.bodies[0].x = x0[0] - DVec3::X * s;
    c.bodies[1].x = x0[1] + DVec3::X * s;
    c.step().unwrap();
    assert_eq!(c.strain_j, 0.0);
    assert!(!c.bond_state[0].intact);
}

#[test]
fn two_block_oscillator_period_and_energy() {
    let a = 1e-4;
    let p = quiet_params();
    let m = column(2, a, 0, &p);
    let b = &m.bonds[0];
    let k = b.section.kn_pa_m * b.section.area_m2;
    assert!(
        (b.section.kn_pa_m - 1.9e9 / a).abs() < 1e-3,
        "face mode: kn_bar = E / L, L = a"
    );
    let mass = m.blocks[0].mass_kg;
    let t_exp = 2.0 * std::f64::consts::PI * (0.5 * mass / k).sqrt();
    let mut c = Crusher::new(m, p).unwrap();
    c.platens_enabled = false;
    // A small step keeps the leapfrog's period error (~(omega dt)^2 / 24) below 0.1 %.
    c.dt_s = 0.1 * c.dt_crit_s;
    let v0 = 1e-4;
    c.bodies[0].v = DVec3::new(-v0, 0.0, 0.0);
    c.bodies[1].v = DVec3::new(v0, 0.0, 0.0);
    let e0 = c.kinetic_j();
    let mut crossings = Vec::new();
    let mut prev = c.bodies[1].v.x;
    let mut emax: f64 = 0.0;
    for _ in 0..((4.0 * t_exp / c.dt_s) as usize) {
        c.step().unwrap();
        let vx = c.bodies[1].v.x;
        if prev > 0.0 && vx <= 0.0 {
            crossings.push(c.time_s);
        }
        prev = vx;
        // Kinetic (half-step velocity) + strain is conserved to O(dt^2).
        emax = emax.max(((c.kinetic_j() + c.strain_j) - e0).abs() / e0);
    }
    assert!(crossings.len() >= 3, "{crossings:?}");
    let period = crossings[2] - crossings[1];
    assert!(
        (period - t_exp).abs() / t_exp < 1e-2,
        "period {period} vs {t_exp}"
    );
    assert!(emax < 0.05, "energy error {emax}");
    assert!(c.recorder.breaks.is_empty());
}

#[test]
fn time_step_stability() {
    let a = 1e-4;
    let p = quiet_params();
    let run = |factor: f64| -> f64 {
        let m = column(3, a, 0, &p);
        let mut c = Crusher::new(m, p.clone()).unwrap();
        c.platens_enabled = false;
        c.dt_s = factor * c.dt_crit_s;
        c.bodies[1].v = DVec3::new(1e-4, 2e-5, -3e-5);
        c.bodies[1].l = DVec3::new(1e-16, 0.0, 2e-16);
        let e0 = c.kinetic_j();
        let mut emax: f64 = 0.0;
        for _ in 0..3000 {
            c.step().unwrap();
            emax = emax.max(c.kinetic_j() + c.strain_j);
            if !emax.is_finite() || emax > 1e6 * e0 {
                break;
            }
        }
        emax / e0
    };
    let stable = run(0.9);
    assert!(stable < 1.5, "0.9 dt_crit must stay bounded: {stable}");
    let unstable = run(4.0);
    assert!(
        !unstable.is_finite() || unstable > 1e3,
        "4 dt_crit must diverge: {unstable}"
    );
}

#[test]
fn bonded_column_stiffness_matches_e_a_over_l() {
    // Column of 4 cubes along z between the platens: 3 bonds of E A / a in series with the two
    // platen springs pi E_w R_eq.
    let a = 1e-4;
    let p = Params {
        // Unbreakable here (the largest strengths Params::validate accepts).
        bond_tensile_strength_pa: 1e11,
        bond_cohesion_pa: 1e11,
        // The smallest modulus Params::validate accepts: 1.9e9 / 1e3 leaves the linear part
        // under 1e-6 of the bond stiffness.
        block_modulus_pa: 1e3,
        ramp_time_s: 1e-6,
        // Long enough for the ring-down after the ramp to leave the secant: at 2e-3 the run
        // was ~220 steps with the contact-following time step, and the secant read +4.2 %
        // (+1.7 % recording every step); at 1e-2 it reads +0.2 % (and +0.5 % with the
        // old, smaller fixed step).
        max_closure_ratio: 1e-2,
        record_every: 10,
        ..Params::default()
    };
    let m = column(4, a, 2, &p);
    let kb = m.bonds[0].section.kn_pa_m * m.bonds[0].section.area_m2;
    let r_eq = m.blocks[0].r_eq_m;
    let kw = std::f64::consts::PI * p.wall_modulus_pa * r_eq;
    let k_exp = 1.0 / (3.0 / kb + 2.0 / kw);
    let mut c = Crusher::new(m, p).unwrap();
    c.run(|_| {}).unwrap();
    // Secant stiffness between 40 % and 100 % of the closure (past the ramp).
    let rows = &c.recorder.rows;
    let last = rows.last().unwrap();
    let mid = rows
        .iter()
        .find(|r| r.displacement_m > 0.4 * last.displacement_m)
        .unwrap();
    let k = (last.force_top_n - mid.force_top_n) / (last.displacement_m - mid.displacement_m);
    assert!(
        (k - k_exp).abs() / k_exp < 0.02,
        "stiffness {k:.4e} vs {k_exp:.4e}"
    );
    // Quasi-static: both platens carry the same force.
    assert!((last.force_top_n - last.force_bottom_n).abs() < 0.02 * last.force_top_n);
}

#[test]
fn unstable_time_step_is_refused_or_diagnosed() {
    let a = 1e-4;
    // A requested time step above the critical one is refused up front.
    let p = Params {
        dt_s: Some(1e-3),
        ..Params::default()
    };
    let m = column(2, a, 2, &p);
    assert!(matches!(
        Crusher::new(m, p),
        Err(grainbreak_dem::DemError::InvalidParameter { name: "dt_s", .. })
    ));
    // Forcing one anyway: the run stops with a diagnostic instead of writing garbage.
    let p = Params {
        record_every: 10,
        ramp_time_s: 0.0,
        ..Params::default()
    };
    let m = column(3, a, 2, &p);
    let mut c = Crusher::new(m, p).unwrap();
    c.dt_s = 5.0 * c.dt_crit_s;
    let r = c.run(|_| {});
    assert!(
        matches!(r, Err(grainbreak_dem::DemError::Unstable { .. })),
        "{r:?}"
    );
}

/// Three cubes in a row; the first two glued into one rigid body (the bond between them made a
/// rigid link, as `model::merge` does for small pieces), the third bonded elastically. The third
/// is set moving sideways, so the bond shears and twists the glued pair: the pair must move as
/// one rigid body (distance and relative orientation of its blocks fixed) while linear and
/// angular momentum of the whole stay what they were (no damping, no platens).
#[test]
fn glued_blocks_move_as_one_rigid_body() {
    let a = 1e-4;
    let p = Params {
        local_damping: 0.0,
        ..Params::default()
    };
    let mut m = column(3, a, 0, &p);
    assert_eq!(m.bonds.len(), 2);
    let k = m
        .bonds
        .iter()
        .position(|b| (b.a.min(b.b), b.a.max(b.b)) == (0, 1))
        .unwrap();
    m.bonds[k].rigid = true;
    let mut c = Crusher::new(m, p).unwrap();
    c.platens_enabled = false;
    c.bodies[2].v = DVec3::new(0.0, 2e-3, 0.0);
    let momentum = |c: &Crusher| c.bodies.iter().map(|b| b.v * b.mass_kg).sum::<DVec3>();
    let ang_momentum = |c: &Crusher| {
        c.bodies
            .iter()
            .map(|b| b.x.cross(b.v * b.mass_kg) + b.l)
            .sum::<DVec3>()
    };
    let p0 = momentum(&c);
    let d0 = (c.bodies[1].x - c.bodies[0].x).length();
    let q_rel0 = c.bodies[0].q.inverse() * c.bodies[1].q;
    let mut max_l: f64 = 0.0;
    for _ in 0..4000 {
        c.step().unwrap();
        max_l = max_l.max(ang_momentum(&c).length());
    }
    let p1 = momentum(&c);
    assert!((p1 - p0).length() < 1e-9 * p0.length(), "{p0:?} -> {p1:?}");
    // The pair turned (the test can fail) ...
    let turned = c.bodies[0]
        .q
        .angle_between(glam::DQuat::IDENTITY)
        .min(c.bodies[0].q.angle_between(c.model.blocks[0].q0));
    assert!(turned > 1e-6, "the glued pair did not rotate: {turned}");
    // ... rigidly.
    let d1 = (c.bodies[1].x - c.bodies[0].x).length();
    assert!((d1 - d0).abs() < 1e-12 * d0, "{d0} -> {d1}");
    let q_rel1 = c.bodies[0].q.inverse() * c.bodies[1].q;
    assert!(q_rel0.angle_between(q_rel1) < 1e-9);
    // The velocities of the glued blocks are those of one rigid body.
    let (b0, b1) = (&c.bodies[0], &c.bodies[1]);
    assert!((b0.w - b1.w).length() <= 1e-12 * b0.w.length().max(1e-300));
    let dv = b1.v - b0.v - b0.w.cross(b1.x - b0.x);
    assert!(
        dv.length() < 1e-9 * b1.v.length().max(b0.v.length()),
        "{dv:?}"
    );
    // Angular momentum about the origin: leapfrog keeps it to O(dt^2) of the oscillation.
    let l1 = ang_momentum(&c);
    let l0 = ang_momentum(&{
        let mut c0 = Crusher::new(c.model.clone(), c.p.clone()).unwrap();
        c0.bodies[2].v = DVec3::new(0.0, 2e-3, 0.0);
        c0
    });
    assert!((l1 - l0).length() < 1e-3 * l0.length(), "{l0:?} -> {l1:?}");
    assert!(max_l < 1.01 * l0.length());
}
