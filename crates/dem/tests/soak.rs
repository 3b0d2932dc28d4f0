//! Soak (issue 16): many crushes of random grains, seeds and parameters inside the valid
//! ranges; no panic, no NaN, no unstable run, every fragment set adding up to the grain.
//!
//! Ignored by default (1000 runs took 21 minutes here on a loaded 2-core machine):
//! `GRAINBREAK_SOAK_N=1000 cargo test --release -p grainbreak-dem --test soak -- --ignored --nocapture`
//! The default test suite runs the first 12 runs of the same sequence (`soak_sample`).

mod common;

use grainbreak_dem::geometry::pose::pose_grain;
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::model::params::BondSection;
use grainbreak_dem::output::finish;
use grainbreak_dem::run::{Crusher, StopReason};
use grainbreak_dem::Params;
use grainbreak_morph::TriMesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A star-shaped random grain: an ellipsoid (semi-axes `r`) whose radius is modulated by three
/// random low-order waves of relative amplitude up to `bump` (lumpy, some concave regions).
fn random_grain(rng: &mut ChaCha8Rng) -> TriMesh {
    let scale = rng.random_range(0.3e-3..1.5e-3);
    let r = [
        scale,
        scale * rng.random_range(0.5..1.0),
        scale * rng.random_range(0.35..1.0),
    ];
    let bump = rng.random_range(0.0..0.25);
    let waves: Vec<([f64; 3], f64, f64)> = (0..3)
        .map(|_| {
            let k = [
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            ];
            (k, rng.random_range(0.0..std::f64::consts::TAU), bump / 3.0)
        })
        .collect();
    let (v, t) = common::unit_sphere(3);
    let v = v
        .iter()
        .map(|p| {
            let m: f64 = 1.0
                + waves
                    .iter()
                    .map(|(k, ph, a)| a * (k[0] * p[0] + k[1] * p[1] + k[2] * p[2] + ph).sin())
                    .sum::<f64>();
            [p[0] * r[0] * m, p[1] * r[1] * m, p[2] * r[2] * m]
        })
        .collect();
    TriMesh::new(v, t)
}

/// Parameters drawn inside the documented ranges (`Params::validate`), kept cheap: few
/// blocks, fast platens, a bounded closure.
fn random_params(rng: &mut ChaCha8Rng, scale_m: f64) -> Params {
    let sections = [BondSection::Face, BondSection::Pfc, BondSection::PfcArea];
    Params {
        n_blocks: rng.random_range(10..48),
        seed: rng.random(),
        bond_section: sections[rng.random_range(0..3)],
        platen_velocity_m_s: rng.random_range(0.05..0.4),
        ramp_time_s: rng.random_range(0.0..1e-4) * scale_m / 1e-3,
        timestep_safety: rng.random_range(0.2..0.9),
        friction: rng.random_range(0.1..1.0),
        local_damping: rng.random_range(0.2..0.8),
        density_kg_m3: rng.random_range(1500.0..4000.0),
        bond_radius_multiplier: rng.random_range(0.5..1.0),
        max_closure_ratio: 0.35,
        record_every: rng.random_range(1..200),
        max_steps: 400_000,
        ..Params::default()
    }
}

#[derive(Default, Debug)]
struct Tally {
    runs: usize,
    failure: usize,
    max_closure: usize,
    max_steps: usize,
    build_refused: usize,
    errors: Vec<String>,
    nan: Vec<String>,
    volume_mismatch: Vec<String>,
    worst_mismatch: f64,
}

fn soak(n: usize) -> Tally {
    let mut rng = ChaCha8Rng::seed_from_u64(20261224);
    let mut t = Tally::default();
    for i in 0..n {
        let mesh = random_grain(&mut rng);
        let (posed, _) = pose_grain(&mesh);
        let scale = posed
            .vertices
            .iter()
            .map(|p| p[0].abs().max(p[1].abs()).max(p[2].abs()))
            .fold(0.0, f64::max);
        let p = random_params(&mut rng, scale);
        let tag = format!("run {i} (n_blocks {}, seed {})", p.n_blocks, p.seed);
        t.runs += 1;
        p.validate()
            .unwrap_or_else(|e| panic!("{tag}: drew invalid parameters: {e}"));
        let model = match build_block_model(&posed, &p) {
            Ok(m) => m,
            // A clear refusal (e.g. too few blocks after the cut) is an outcome, not a defect.
            Err(_) => {
                t.build_refused += 1;
                continue;
            }
        };
        let mut c = match Crusher::new(model, p) {
            Ok(c) => c,
            Err(e) => {
                t.errors.push(format!("{tag}: new: {e}"));
                continue;
            }
        };
        let stop = match c.run(|_| {}) {
            Ok(s) => s,
            // The crusher refuses to go on when energies or positions stop being finite.
            Err(e) => {
                t.errors.push(format!("{tag}: run: {e}"));
                continue;
            }
        };
        match stop {
            StopReason::Failure => t.failure += 1,
            StopReason::MaxClosure => t.max_closure += 1,
            StopReason::MaxSteps => t.max_steps += 1,
            StopReason::Caller => unreachable!("no caller stop in the soak"),
        }
        let out = finish(&c, stop, 1.0, 1);
        let s = &out.summary;
        let finite = [
            s.peak_force_n,
            s.sigma_f_pa,
            s.displacement_at_peak_m,
            s.d_eq_m,
        ]
        .iter()
        .all(|x| x.is_finite())
            && c.recorder
                .rows
                .iter()
                .all(|r| r.force_top_n.is_finite() && r.force_bottom_n.is_finite());
        if !finite {
            t.nan.push(tag.clone());
        }
        let vsum: f64 = out.fragments.iter().map(|f| f.volume_m3).sum();
        let gv = c.model.report.block_volume_m3;
        let rel = (vsum - gv).abs() / gv;
        t.worst_mismatch = t.worst_mismatch.max(rel);
        if rel > 1e-9 {
            t.volume_mismatch.push(format!("{tag}: {rel:e}"));
        }
    }
    t
}

fn check(t: &Tally) {
    eprintln!("{t:#?}");
    assert!(t.errors.is_empty(), "{:?}", t.errors);
    assert!(t.nan.is_empty(), "{:?}", t.nan);
    assert!(t.volume_mismatch.is_empty(), "{:?}", t.volume_mismatch);
    // Almost every grain is built (a lumpy 8-block grain may be refused, with a message).
    assert!(t.build_refused * 10 <= t.runs, "{t:?}");
}

#[test]
fn soak_sample() {
    check(&soak(12));
}

#[test]
#[ignore = "about 10 minutes; GRAINBREAK_SOAK_N sets the count (default 1000)"]
fn soak_full() {
    let n = std::env::var("GRAINBREAK_SOAK_N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    check(&soak(n));
}
