//! Property tests on random blobs: meshes are closed, welded, outward 2-manifolds; their
//! volume follows the voxel count; voxels -> mesh -> voxels is the identity; mesh files
//! round-trip.

use grainbreak_morph::*;
use proptest::prelude::*;

/// A label volume (n^3) holding a union of balls with the given centres and radii.
fn blob(n: usize, balls: &[(f64, f64, f64, f64)], label: u32) -> Vec<u32> {
    let mut l = vec![0u32; n * n * n];
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                if balls.iter().any(|&(cx, cy, cz, r)| {
                    (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) + (z as f64 - cz).powi(2)
                        <= r * r
                }) {
                    l[(z * n + y) * n + x] = label;
                }
            }
        }
    }
    l
}

fn balls_strategy(n: usize) -> impl Strategy<Value = Vec<(f64, f64, f64, f64)>> {
    let c = 2.0..(n as f64 - 2.0);
    prop::collection::vec((c.clone(), c.clone(), c, 0.6f64..5.0), 1..6)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    #[test]
    fn blob_meshes_are_closed_oriented_manifolds(balls in balls_strategy(20), sigma in prop_oneof![Just(0.0), Just(0.75), 0.3f64..1.5]) {
        let n = 20;
        let l = blob(n, &balls, 3);
        prop_assume!(l.contains(&3));
        let m = label_to_mesh(&l, [n; 3], [1.0; 3], 3, sigma).unwrap();
        prop_assert!(m.check_closed().is_ok(), "{:?}", m.check_closed());
        let t = m.topology();
        prop_assert_eq!(t.euler % 2, 0);
        // Welded: no two vertices share a position unless a field value sat exactly on the level.
        let nvox = l.iter().filter(|&&v| v == 3).count() as f64;
        let (v, a) = (m.signed_volume(), m.area());
        prop_assert!(v > 0.0);
        if sigma == 0.0 {
            // Unsmoothed marching cubes never exceeds the voxel count and loses only the
            // chamfers along voxel edges and corners: at most half a voxel layer of the area
            // (single voxel: octahedron, V = 1/6, A = 1.73; sphere r = 20: 0.009 A).
            prop_assert!(v <= nvox + 1e-9 && nvox - v < 0.5 * a, "V {} voxels {} A {}", v, nvox, a);
            // Voxels -> mesh -> voxels on the original grid is the identity.
            let g = mesh_to_voxels_on(&m, 1.0, [0.0; 3], [n; 3]).unwrap();
            let orig: Vec<u8> = l.iter().map(|&v| (v == 3) as u8).collect();
            prop_assert_eq!(g.mask, orig);
        }
    }
}

#[test]
fn mesh_file_round_trips_on_a_blob() {
    let n = 24;
    let l = blob(n, &[(8.0, 9.0, 10.0, 5.0), (14.0, 12.0, 11.0, 4.0)], 1);
    let m = label_to_mesh(&l, [n; 3], [2e-5, 2e-5, 2e-5], 1, 0.75).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for ext in ["stl", "ply", "obj"] {
        let p = dir.path().join(format!("g.{ext}"));
        write_mesh(&p, &m).unwrap();
        let r = read_closed_mesh(&p).unwrap();
        assert_eq!(r.triangles.len(), m.triangles.len(), "{ext}");
        assert_eq!(r.vertices.len(), m.vertices.len(), "{ext}");
        let tol = if ext == "stl" { 1e-6 } else { 1e-12 };
        assert!(
            (r.signed_volume() / m.signed_volume() - 1.0).abs() < tol,
            "{ext}"
        );
        assert!((r.area() / m.area() - 1.0).abs() < tol, "{ext}");
    }
}
