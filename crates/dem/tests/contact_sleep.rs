//! Sleeping of unbonded pairs that touch without overlapping (issue 6, speed of the crusher).
//!
//! Unbonded Voronoi neighbours touch with a zero gap. The narrow phase used to recompute such a
//! pair exactly (separating axes + clipping) at every step, because a pair seen apart by a gap
//! `g` slept only until its blocks had moved by `g`: on sand_finer.stl 33 of the 53 awake pairs
//! per step were clipped exactly. A pair now sleeps for at least the geometry refresh distance
//! (`0.01 x margin`) of block travel, the tolerance with which existing contacts refresh their
//! geometry, so a contact that starts during the sleep is found at most that much late.

use glam::DVec3;
use grainbreak_dem::geometry::polyhedron::{ConvexPolyhedron, FaceTag};
use grainbreak_dem::model::block::Block;
use grainbreak_dem::model::bond::linear_stiffness;
use grainbreak_dem::model::{BlockModel, ModelReport};
use grainbreak_dem::run::Crusher;
use grainbreak_dem::Params;

/// Two unbonded cubes of side `a`, face to face along x with a zero gap.
fn touching_pair(a: f64, p: &Params) -> BlockModel {
    let h = 0.5 * a;
    let ca = ConvexPolyhedron::from_box(DVec3::splat(-h), DVec3::splat(h), FaceTag::Other);
    let cb = ConvexPolyhedron::from_box(
        DVec3::new(h, -h, -h),
        DVec3::new(3.0 * h, h, h),
        FaceTag::Other,
    );
    BlockModel {
        blocks: vec![
            Block::from_world(&ca, p.density_kg_m3, 0),
            Block::from_world(&cb, p.density_kg_m3, 1),
        ],
        bonds: Vec::new(),
        report: ModelReport::default(),
    }
}

#[test]
fn touching_pair_at_rest_is_not_recomputed_every_step() {
    let p = Params {
        local_damping: 0.0,
        ..Params::default()
    };
    let mut c = Crusher::new(touching_pair(1e-4, &p), p).unwrap();
    c.platens_enabled = false;
    c.dt_s = 0.5 * c.dt_crit_s;
    assert_eq!(c.n_near_pairs(), 1);
    for _ in 0..1000 {
        c.step().unwrap();
    }
    // One exact evaluation (zero gap: no contact), then the pair sleeps: its blocks do not move.
    assert_eq!(c.counters.exact_pair_evals, 1);
    assert_eq!(c.strain_j, 0.0);
    assert_eq!(c.kinetic_j(), 0.0);
}

#[test]
fn approaching_block_is_found_within_the_refresh_travel() {
    let a = 1e-4;
    let p = Params {
        local_damping: 0.0,
        ..Params::default()
    };
    let model = touching_pair(a, &p);
    let (kn, _) = linear_stiffness(&model.blocks[0], &model.blocks[1], &p);
    let mut c = Crusher::new(model, p).unwrap();
    c.platens_enabled = false;
    let dt = 0.5 * c.dt_crit_s;
    c.dt_s = dt;
    // A first step at rest: the pair is seen touching and goes to sleep.
    c.step().unwrap();
    assert_eq!(c.counters.exact_pair_evals, 1);
    let refresh = 0.01 * c.margin_m;
    let v = 0.04;
    c.bodies[1].v = DVec3::new(-v, 0.0, 0.0);
    let t0 = c.time_s;
    let mut found = None;
    for _ in 0..100_000 {
        c.step().unwrap();
        if c.strain_j > 0.0 {
            found = Some(c.time_s);
            break;
        }
    }
    let t1 = found.expect("the contact was never found");
    // Found no later than one step after B has travelled the refresh distance.
    let travel = v * (t1 - t0);
    assert!(
        travel <= refresh + 2.0 * v * dt,
        "found after {travel:.3e} m of travel, refresh distance {refresh:.3e} m"
    );
    // The overlap is then the free travel of B before this step (no force acted yet), and the
    // contact stores kn d^2 / 2 of it.
    let d = v * (t1 - t0 - dt);
    let e = 0.5 * kn * d * d;
    assert!(
        (c.strain_j - e).abs() <= 1e-6 * e,
        "strain {} J, expected {e} J (overlap {d:.3e} m)",
        c.strain_j
    );
    assert!(
        c.counters.exact_pair_evals <= 3,
        "{} exact evaluations",
        c.counters.exact_pair_evals
    );
}
