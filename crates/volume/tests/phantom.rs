//! The phantom's labels agree with its analytic ground truth, and it is deterministic.

use grainbreak_volume::phantom::{generate, touching_fraction, Packing, PhantomParams};

fn small(seed: u64, packing: Packing) -> PhantomParams {
    PhantomParams {
        shape: [48, 96, 96],
        n_grains: 30,
        seed,
        packing,
        ..PhantomParams::default()
    }
}

#[test]
fn labels_match_exact_volumes_and_dimensions() {
    let ph = generate(&PhantomParams {
        shape: [96, 128, 128],
        n_grains: 25,
        ..small(7, Packing::Dense)
    })
    .unwrap();
    let h = ph.params.voxel_size_m;
    let v_vox = h * h * h;
    let mut checked = 0;
    for g in ph.grains.iter().filter(|g| !g.touches_border) {
        // Counting voxel centres errs by about half a voxel layer over part of the surface;
        // bound it by 0.3 * A * h (the mean of |error| is far smaller).
        let err = (g.n_voxels as f64 * v_vox - g.volume_m3).abs();
        assert!(
            err < 0.3 * g.area_m2 * h,
            "grain {}: {} voxels vs V = {:e} m3",
            g.label,
            g.n_voxels,
            g.volume_m3
        );
        // Principal extents from the voxel centres along the exact axes: within 2 voxels.
        let [nz, ny, nx] = ph.labels.shape();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    if ph.labels.get(z, y, x) == g.label {
                        let p = [
                            (x as f64 + 0.5) * h,
                            (y as f64 + 0.5) * h,
                            (z as f64 + 0.5) * h,
                        ];
                        for k in 0..3 {
                            let t = p[0] * g.axes[k][0] + p[1] * g.axes[k][1] + p[2] * g.axes[k][2];
                            lo[k] = lo[k].min(t);
                            hi[k] = hi[k].max(t);
                        }
                    }
                }
            }
        }
        let mut ext: Vec<f64> = (0..3).map(|k| hi[k] - lo[k] + h).collect();
        ext.sort_by(|a, b| b.total_cmp(a));
        for (e, t) in ext.iter().zip([g.a_m, g.b_m, g.c_m]) {
            assert!(
                (e - t).abs() < 2.0 * h,
                "grain {}: extent {e:e} vs exact {t:e}",
                g.label
            );
        }
        assert!(
            g.si > 0.6 && g.si < 0.99,
            "sphericity {} of an angular grain",
            g.si
        );
        checked += 1;
    }
    assert!(checked >= 3, "too few interior grains to check ({checked})");
}

#[test]
fn dense_packing_touches_and_sparse_does_not() {
    let dense = generate(&small(3, Packing::Dense)).unwrap();
    let sparse = generate(&small(3, Packing::Sparse)).unwrap();
    let fd = touching_fraction(&dense.labels);
    let fs = touching_fraction(&sparse.labels);
    assert!(fd > 0.8, "dense: only {fd} of grains touch");
    assert!(fs < 0.35, "sparse: {fs} of grains touch");
    assert!(
        dense.grains.iter().any(|g| !g.convex),
        "no non-convex grains"
    );
    // Grey values: pores dark, grains bright.
    let (mut gs, mut ps, mut gn, mut pn) = (0.0, 0.0, 0usize, 0usize);
    for (g, l) in dense.grey.data().iter().zip(dense.labels.data()) {
        if *l > 0 {
            gs += *g as f64;
            gn += 1;
        } else {
            ps += *g as f64;
            pn += 1;
        }
    }
    assert!(gs / gn as f64 > ps / pn as f64 + 10000.0);
}

#[test]
fn same_seed_same_phantom_and_seeds_differ() {
    let a = generate(&small(11, Packing::Dense)).unwrap();
    let b = generate(&small(11, Packing::Dense)).unwrap();
    let c = generate(&small(12, Packing::Dense)).unwrap();
    assert_eq!(a.grey.data(), b.grey.data());
    assert_eq!(a.labels.data(), b.labels.data());
    assert_ne!(a.labels.data(), c.labels.data());
    // Thread count does not change the result.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let d = pool.install(|| generate(&small(11, Packing::Dense)).unwrap());
    assert_eq!(a.grey.data(), d.grey.data());
}

#[test]
fn absurd_parameters_are_refused() {
    for p in [
        PhantomParams {
            n_grains: 0,
            ..small(1, Packing::Dense)
        },
        PhantomParams {
            shape: [2, 96, 96],
            ..small(1, Packing::Dense)
        },
        PhantomParams {
            voxel_size_m: f64::NAN,
            ..small(1, Packing::Dense)
        },
        PhantomParams {
            d_min_m: 2e-3,
            d_max_m: 1e-3,
            ..small(1, Packing::Dense)
        },
        PhantomParams {
            noise_sd: -1.0,
            ..small(1, Packing::Dense)
        },
    ] {
        assert!(generate(&p).is_err());
    }
}
