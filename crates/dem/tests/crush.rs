//! End-to-end crushes of small grains: failure, force balance, fragments, outputs,
//! determinism across thread counts, scale invariance.

use grainbreak_dem::geometry::pose::pose_grain;
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::output::{finish, write_outputs};
use grainbreak_dem::run::{Crusher, StopReason};
use grainbreak_dem::Params;
mod common;

use common::ellipsoid;

fn test_params(scale: f64) -> Params {
    Params {
        n_blocks: 30,
        seed: 3,
        // 5x the paper's speed keeps the test short; the paper found peak forces barely
        // change up to 0.4 m/s.
        platen_velocity_m_s: 0.2,
        ramp_time_s: 1e-4 * scale,
        record_every: 20,
        max_closure_ratio: 0.4,
        ..Params::default()
    }
}

fn crush(scale: f64, threads: usize) -> Crusher {
    crush_capped(scale, threads, None)
}

fn crush_capped(scale: f64, threads: usize, max_steps: Option<u64>) -> Crusher {
    let mesh = ellipsoid([0.8e-3 * scale, 0.7e-3 * scale, 0.55e-3 * scale], 3);
    let (posed, _) = pose_grain(&mesh);
    let mut p = test_params(scale);
    if let Some(m) = max_steps {
        p.max_steps = m;
    }
    let model = build_block_model(&posed, &p).unwrap();
    let mut c = Crusher::new(model, p).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let stop = pool.install(|| c.run(|_| {})).unwrap();
    if max_steps.is_none() {
        assert_eq!(
            stop,
            StopReason::Failure,
            "the grain must fail (peak {} N)",
            c.monitor.peak_force_n
        );
    }
    c
}

#[test]
fn small_grain_fails_with_balanced_platens_and_fragments() {
    let c = crush(1.0, 2);
    assert!(
        c.monitor.peak_force_n > 1.0,
        "peak {}",
        c.monitor.peak_force_n
    );
    assert!(c.n_tension + c.n_shear > 5);
    // A clear elastic rise: the force at half the peak closure is well below the peak.
    let half = c
        .recorder
        .rows
        .iter()
        .find(|r| r.displacement_m >= 0.5 * c.monitor.peak_closure_m)
        .unwrap();
    assert!(0.5 * (half.force_top_n + half.force_bottom_n) < 0.8 * c.monitor.peak_force_n);
    let qs = c.quasi_static();
    eprintln!(
        "steps {} peak {} rebuilds {} qs {qs:?}",
        c.step_count, c.monitor.peak_force_n, c.counters.rebuilds
    );
    // A 30-block grain at 5x the paper's speed is coarse and fast; the 500-block figures at
    // 0.04 m/s are reported by the ignored full run. Still bounded here.
    assert!(qs.max_force_mismatch < 0.15, "{qs:?}");
    assert!(qs.max_kinetic_strain_ratio < 0.15, "{qs:?}");
    let out = finish(&c, StopReason::Failure, 1.0, 2);
    assert!(
        out.summary.n_fragments >= 2,
        "{:?}",
        out.summary.fragments_strict
    );
    let vsum: f64 = out.fragments.iter().map(|f| f.volume_m3).sum();
    assert!((vsum - c.model.report.block_volume_m3).abs() < 1e-12 * vsum.max(1e-30) + 1e-24);
    let dir = tempfile::tempdir().unwrap();
    write_outputs(dir.path(), &c, &out).unwrap();
    for f in [
        "force_displacement.csv",
        "summary.json",
        "bond_breaks.csv",
        "fragments.csv",
        "blocks_after.vtu",
        "bonds_after.vtp",
        "platens_after.vtp",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    let sig = s["sigma_f_pa"].as_f64().unwrap();
    assert!((sig - c.monitor.peak_force_n / c.gap0_m.powi(2)).abs() < 1e-6 * sig);
    assert_eq!(s["params"]["seed"].as_u64(), Some(3));
    let csv = std::fs::read_to_string(dir.path().join("force_displacement.csv")).unwrap();
    assert!(csv.starts_with("step,time_s,gap_m,displacement_m,force_top_n,force_bottom_n,kinetic_j,strain_j,broken_tension,broken_shear"));
    assert_eq!(csv.lines().count(), c.recorder.rows.len() + 1);
    // Fragment surfaces: every one closed and outward, enclosing the fragment's volume, with
    // the area of fragments.csv, and a sphericity below 1 (a union of convex blocks counted
    // with its inner faces came out at a third of the true value).
    for f in &out.fragments {
        let t = f.surface.topology();
        assert!(
            t.is_closed_oriented(),
            "fragment {} ({} blocks): {t:?}",
            f.id,
            f.blocks.len()
        );
        assert!(
            (f.surface.signed_volume() / f.volume_m3 - 1.0).abs() < 1e-6,
            "fragment {}",
            f.id
        );
        assert!((f.surface.area() - f.area_m2).abs() <= 1e-12 * f.area_m2);
        assert!(f.si > 0.3 && f.si < 1.0, "fragment {} SI {}", f.id, f.si);
        assert!(f.a_m >= f.b_m && f.b_m >= f.c_m, "fragment {}", f.id);
    }
    let big = &out.fragments[0];
    let ply = std::fs::read_to_string(dir.path().join("fragments/fragment_000.ply")).unwrap();
    assert!(ply.starts_with("ply"));
    assert!(big.volume_m3 > 0.05 * c.model.report.block_volume_m3);
    let frag_csv = std::fs::read_to_string(dir.path().join("fragments.csv")).unwrap();
    assert!(frag_csv.starts_with("id,blocks,volume_m3,d_eq_m,centroid_x_m,centroid_y_m,centroid_z_m,a_m,b_m,c_m,area_m2,si,primary"));
}

/// Before loading, the whole block model is one fragment whose surface is the grain's: the
/// inner faces cancel, whichever bonds exist. Its area is the area of the blocks' faces on
/// the grain surface (plus the small steps where neighbouring cut cells differ), so within a
/// few per cent of the ellipsoid mesh's, and nowhere near the sum of all block faces.
#[test]
fn intact_model_surface_is_the_grain_surface() {
    let mesh = ellipsoid([0.6e-3, 0.45e-3, 0.35e-3], 3);
    let (posed, _) = pose_grain(&mesh);
    let p = Params {
        n_blocks: 40,
        ..Params::default()
    };
    let model = build_block_model(&posed, &p).unwrap();
    let (pos, rot): (Vec<_>, Vec<_>) = model.blocks.iter().map(|b| (b.x0_m, b.q0)).unzip();
    let all: Vec<usize> = (0..model.blocks.len()).collect();
    let s = grainbreak_dem::fragment_surface::fragment_surface(&model.blocks, &pos, &rot, &all);
    assert!(s.topology().is_closed_oriented(), "{:?}", s.topology());
    let v: f64 = model.blocks.iter().map(|b| b.volume_m3).sum();
    assert!((s.signed_volume() / v - 1.0).abs() < 1e-6);
    let faces: f64 = model.blocks.iter().map(|b| b.shape.area()).sum();
    let ratio = s.area() / posed.area();
    eprintln!(
        "union area / mesh area {ratio:.4}; all block faces / mesh area {:.3}",
        faces / posed.area()
    );
    // The ellipsoid is convex, so the cut follows its facets exactly.
    assert!((ratio - 1.0).abs() < 1e-3, "{ratio}");
    assert!(faces > 2.0 * s.area());
}

#[test]
fn results_do_not_depend_on_thread_count() {
    // Up to the start of the fracture (bonds breaking, contacts forming), bit for bit.
    let a = crush_capped(1.0, 1, Some(9000));
    let b = crush_capped(1.0, 2, Some(9000));
    assert!(
        a.n_tension + a.n_shear > 0,
        "the capped run must include breakage"
    );
    assert_eq!(a.step_count, b.step_count);
    assert_eq!(
        a.monitor.peak_force_n.to_bits(),
        b.monitor.peak_force_n.to_bits()
    );
    assert_eq!(a.recorder.breaks.len(), b.recorder.breaks.len());
    for (x, y) in a.recorder.rows.iter().zip(&b.recorder.rows) {
        assert_eq!(
            x.force_top_n.to_bits(),
            y.force_top_n.to_bits(),
            "step {}",
            x.step
        );
    }
}

/// The AVX2 lanes of the bond and integration kernels against their scalar reference on a
/// whole crush to failure (contacts, breaks, releases, fragments flying): every recorded row
/// and every break bit for bit.
#[test]
fn vector_kernels_equal_the_scalar_paths() {
    // Without AVX2 both runs would take the scalar paths: nothing to compare.
    if grainbreak_dem::cpu::Avx2::detect().is_none() {
        return;
    }
    let run = |vector: bool| {
        let mesh = ellipsoid([0.8e-3, 0.7e-3, 0.55e-3], 3);
        let (posed, _) = pose_grain(&mesh);
        let p = test_params(1.0);
        let model = build_block_model(&posed, &p).unwrap();
        let mut c = Crusher::new(model, p).unwrap();
        c.use_vector_kernels(vector);
        assert_eq!(c.run(|_| {}).unwrap(), StopReason::Failure);
        c
    };
    let (a, b) = (run(true), run(false));
    assert_eq!(a.step_count, b.step_count);
    assert_eq!(a.recorder.rows.len(), b.recorder.rows.len());
    for (x, y) in a.recorder.rows.iter().zip(&b.recorder.rows) {
        for (u, v) in [
            (x.force_top_n, y.force_top_n),
            (x.force_bottom_n, y.force_bottom_n),
            (x.kinetic_j, y.kinetic_j),
            (x.strain_j, y.strain_j),
        ] {
            assert_eq!(u.to_bits(), v.to_bits(), "step {}", x.step);
        }
    }
    assert_eq!(a.recorder.breaks.len(), b.recorder.breaks.len());
    for (x, y) in a.recorder.breaks.iter().zip(&b.recorder.breaks) {
        assert_eq!((x.step, x.bond), (y.step, y.bond));
        assert_eq!(x.sigma_pa.to_bits(), y.sigma_pa.to_bits());
    }
    for (x, y) in a.bodies.iter().zip(&b.bodies) {
        assert_eq!(
            x.x.to_array().map(f64::to_bits),
            y.x.to_array().map(f64::to_bits)
        );
    }
}

/// Scaling the grain by 2 (same seeds, ramp scaled with it) scales F_peak by 4 and keeps
/// sigma_f. Run: cargo test --release -p grainbreak-dem --test crush -- --ignored
#[test]
#[ignore]
fn scale_invariance() {
    let a = crush(1.0, 2);
    let b = crush(2.0, 2);
    let ratio = b.monitor.peak_force_n / a.monitor.peak_force_n;
    assert!((ratio - 4.0).abs() < 0.2, "F ratio {ratio}");
    let sa = a.monitor.peak_force_n / a.gap0_m.powi(2);
    let sb = b.monitor.peak_force_n / b.gap0_m.powi(2);
    assert!((sa - sb).abs() / sa < 0.05, "sigma {sa} vs {sb}");
}

/// The split rule: this grain splits (largest bonded piece below 0.7 of the volume after the
/// peak) long before the closure limit, and without the rule its run goes on loading the
/// pieces. The rule only ends the run: up to its stop both runs are the same step by step.
#[test]
fn split_rule_stops_at_the_split_not_at_the_rubble() {
    use grainbreak_dem::run::FailureRule;
    let mesh = ellipsoid([0.8e-3, 0.7e-3, 0.55e-3], 3);
    let (posed, _) = pose_grain(&mesh);
    let run = |split: f64| {
        let p = Params {
            split_largest_ratio: split,
            ..test_params(1.0)
        };
        let model = build_block_model(&posed, &p).unwrap();
        let mut c = Crusher::new(model, p).unwrap();
        let stop = c.run(|_| {}).unwrap();
        (c, stop)
    };
    let (with, stop_with) = run(0.7);
    let (without, _) = run(0.0);
    assert_eq!(stop_with, StopReason::Failure);
    assert_eq!(with.monitor.failure_rule, Some(FailureRule::Split));
    assert_ne!(without.monitor.failure_rule, Some(FailureRule::Split));
    assert!(
        2 * with.step_count < without.step_count,
        "{} vs {}",
        with.step_count,
        without.step_count
    );
    // Same physics up to the stop (the last row of `with` may be a partial interval).
    let n = with.recorder.rows.len() - 1;
    for (a, b) in with.recorder.rows[..n].iter().zip(&without.recorder.rows) {
        assert_eq!((a.step, a.force_top_n), (b.step, b.force_top_n));
    }
    let out = finish(&with, stop_with, 1.0, 1);
    assert_eq!(out.summary.failure_rule, Some(FailureRule::Split));
    // Bonds never heal, so the split seen at the detection is still there at the end.
    let total: f64 = out.fragments.iter().map(|f| f.volume_m3).sum();
    let largest = out
        .fragments
        .iter()
        .map(|f| f.volume_m3)
        .fold(0.0, f64::max);
    assert!(largest / total < 0.7, "{}", largest / total);
}

/// The output setting `record_every` must not move the answer: the peak and the failure are
/// tracked on every step (the force filter's window is a closure, not a row interval), so
/// the runs agree bit for bit whatever the row interval, including one that records no row
/// between the first and the last (the old row-averaged monitor gave a 0 N peak there).
#[test]
fn peak_and_failure_do_not_depend_on_record_every() {
    let mesh = ellipsoid([0.8e-3, 0.7e-3, 0.55e-3], 3);
    let (posed, _) = pose_grain(&mesh);
    let run = |record_every: u64| {
        let p = Params {
            record_every,
            ..test_params(1.0)
        };
        let model = build_block_model(&posed, &p).unwrap();
        let mut c = Crusher::new(model, p).unwrap();
        let stop = c.run(|_| {}).unwrap();
        (stop, c)
    };
    let (stop0, c0) = run(20);
    assert_eq!(stop0, StopReason::Failure);
    assert!(c0.monitor.peak_force_n > 1.0);
    for every in [1, 7, 1000, u64::MAX] {
        let (stop, c) = run(every);
        assert_eq!(stop, stop0, "record_every {every}");
        assert_eq!(
            c.monitor.peak_force_n.to_bits(),
            c0.monitor.peak_force_n.to_bits(),
            "record_every {every}"
        );
        assert_eq!(
            c.monitor.peak_step, c0.monitor.peak_step,
            "record_every {every}"
        );
        assert_eq!(c.step_count, c0.step_count, "record_every {every}");
        assert_eq!(
            c.monitor.failure_rule, c0.monitor.failure_rule,
            "record_every {every}"
        );
        let (q, q0) = (c.quasi_static(), c0.quasi_static());
        assert_eq!(
            q.max_force_mismatch.to_bits(),
            q0.max_force_mismatch.to_bits()
        );
        assert_eq!(
            q.max_kinetic_strain_ratio.to_bits(),
            q0.max_kinetic_strain_ratio.to_bits()
        );
        // Rows sample the same filtered force: the rows at steps common to both runs agree.
        for r in &c.recorder.rows {
            if let Some(r0) = c0.recorder.rows.iter().find(|r0| r0.step == r.step) {
                assert_eq!(r.force_top_n.to_bits(), r0.force_top_n.to_bits());
            }
        }
    }
}
