//! Grains meshed by marching cubes from labels (what `grainbreak crush LABELS --label N` and the
//! study crush) at the demo's 80 blocks: the block model must keep the grain volume within 2 %
//! (it lost 2-3 % on phantom grains before the volume-checked surface cut) and glue small
//! pieces so that the number of rigid bodies stays near N_c.

use grainbreak_dem::geometry::pose::{pose_grain, scale_to_d_eq};
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::Params;

fn check(mesh: &grainbreak_morph::TriMesh, what: &str) {
    let (posed, _) = pose_grain(mesh);
    let p = Params {
        n_blocks: 80,
        ..Params::default()
    };
    let bm = build_block_model(&posed, &p).unwrap_or_else(|e| panic!("{what}: {e}"));
    let r = &bm.report;
    eprintln!(
        "{what}: volume error {:+.3} %, {} blocks, {} rigid bodies, {} bonds ({} rigid)",
        100.0 * r.volume_error_rel,
        r.n_blocks,
        r.n_bodies,
        r.n_bonds,
        r.n_rigid_links
    );
    assert!(r.volume_error_rel.abs() < 0.015, "{what}: {r:?}");
    assert!((70..=95).contains(&r.n_bodies), "{what}: {r:?}");
    // Every rigid body holds at least half a mean cell unless nothing was left to glue to.
    let mean_cell = r.grain_volume_m3 / r.n_cells as f64;
    let label = grainbreak_dem::fragments::components(
        bm.blocks.len(),
        bm.bonds
            .iter()
            .filter(|b| b.rigid)
            .map(|b| (b.a as usize, b.b as usize)),
    );
    let mut vol = vec![0.0; bm.blocks.len()];
    for (i, b) in bm.blocks.iter().enumerate() {
        vol[label[i]] += b.volume_m3;
    }
    let small = vol
        .iter()
        .filter(|&&v| v > 0.0 && v < p.cut.merge_volume_ratio * mean_cell)
        .count();
    assert!(small <= 2, "{what}: {small} rigid bodies below half a cell");
}

#[test]
fn marching_cubes_ball_at_80_blocks_keeps_its_volume() {
    let n = 40usize;
    let mut lab = vec![0u32; n * n * n];
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let d = ((x as f64 - 19.5).powi(2)
                    + (y as f64 - 19.5).powi(2)
                    + (z as f64 - 19.5).powi(2))
                .sqrt();
                if d <= 14.5 {
                    lab[(z * n + y) * n + x] = 1;
                }
            }
        }
    }
    let m = grainbreak_morph::label_to_mesh(&lab, [n, n, n], [20e-6; 3], 1, 1.0).unwrap();
    check(&scale_to_d_eq(&m, 1.5e-3).unwrap(), "marching-cubes ball");
}

#[test]
fn phantom_grains_at_80_blocks_keep_their_volume() {
    let ph = grainbreak_volume::phantom::generate(&grainbreak_volume::phantom::PhantomParams {
        shape: [96, 160, 160],
        n_grains: 3,
        ..Default::default()
    })
    .unwrap();
    let l = &ph.labels;
    for g in 1..=3u32 {
        let m =
            grainbreak_morph::label_to_mesh(l.data(), l.shape(), l.spacing_m(), g, 1.0).unwrap();
        check(&m, &format!("phantom grain {g}"));
    }
}
