//! The real sand-grain surface of `shared/data/sand-grain-mesh` (skipped when absent).

use grainbreak_dem::geometry::pose::{pose_grain, scale_to_d_eq};
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::output::finish;
use grainbreak_dem::run::{Crusher, StopReason};
use grainbreak_dem::Params;
use std::path::Path;

fn grain() -> Option<grainbreak_morph::TriMesh> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/sand-grain-mesh/sand_finer.stl");
    if !p.is_file() {
        eprintln!("note: {} not found; skipping", p.display());
        return None;
    }
    let m = grainbreak_morph::read_closed_mesh(&p).unwrap();
    Some(pose_grain(&scale_to_d_eq(&m, 1.5e-3).unwrap()).0)
}

#[test]
fn block_model_of_a_real_grain_passes_its_checks() {
    let Some(m) = grain() else { return };
    let p = Params::default();
    let bm = build_block_model(&m, &p).unwrap();
    let r = &bm.report;
    assert!(r.volume_error_rel.abs() < 0.02, "{r:?}");
    assert!(r.max_interior_face_mismatch < 1e-9, "{r:?}");
    assert!((13.0..=16.5).contains(&r.mean_faces_interior), "{r:?}");
    assert!(r.n_blocks >= 450 && r.n_blocks <= 650, "{r:?}");
    assert!(r.n_bonds > 5 * r.n_blocks, "{r:?}");
    assert!(r.unmatched_face_area_ratio < 0.03, "{r:?}");
}

/// Full 500-block crush of the real grain (~7 s in release on 2 cores; skips without
/// ../shared).
#[test]
fn real_grain_crushes_into_fragments() {
    let Some(m) = grain() else { return };
    let p = Params::default();
    let bm = build_block_model(&m, &p).unwrap();
    let mut c = Crusher::new(bm, p).unwrap();
    let t = std::time::Instant::now();
    let stop = c.run(|_| {}).unwrap();
    let wall = t.elapsed().as_secs_f64();
    let out = finish(&c, stop, wall, rayon::current_num_threads());
    eprintln!("{}", serde_json::to_string_pretty(&out.summary).unwrap());
    assert_eq!(stop, StopReason::Failure);
    assert!(out.summary.peak_force_n > 10.0);
    assert!(out.summary.quasi_static.max_force_mismatch < 0.1);
    assert!(
        out.summary.fragments_loose.n_primary_fragments >= 2
            || out.summary.n_primary_fragments >= 2
    );
    // Every fragment surface closed, enclosing the fragment's volume; fragment sphericities
    // within the range of real grain pieces (the old surfaces with inner faces gave 0.26).
    for f in &out.fragments {
        let t = f.surface.topology();
        assert!(
            t.is_closed_oriented(),
            "fragment {} ({} blocks): {t:?}",
            f.id,
            f.blocks.len()
        );
        assert!((f.surface.signed_volume() / f.volume_m3 - 1.0).abs() < 1e-6);
        assert!(f.si > 0.5 && f.si < 1.0, "fragment {} SI {}", f.id, f.si);
    }
}
