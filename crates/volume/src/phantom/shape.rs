//! Random sand-grain shapes: angular polytopes (random facets around a random ellipsoid),
//! some with a second overlapping lobe so that the grain is mildly non-convex.

use crate::polytope::{dot, norm, scale, Plane, Polytope, Solid, V3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

fn unit<R: Rng>(rng: &mut R) -> V3 {
    loop {
        let v: V3 = [
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        ];
        let l = norm(v);
        if l > 1e-9 {
            return scale(v, 1.0 / l);
        }
    }
}

/// Random rotation matrix (columns = rotated axes), from a random unit quaternion.
fn rotation<R: Rng>(rng: &mut R) -> [V3; 3] {
    let q: [f64; 4] = {
        let v: [f64; 4] = [
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        ];
        let l = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        [v[0] / l, v[1] / l, v[2] / l, v[3] / l]
    };
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + w * z),
            2.0 * (x * z - w * y),
        ],
        [
            2.0 * (x * y - w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z + w * x),
        ],
        [
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// An angular convex polytope around the origin: `n_facets` planes tangent to an ellipsoid of
/// semi-axes `axes` (rotated at random), each pulled in by up to `roughness`, so facets have
/// unequal sizes and edges are sharp, like crushed quartz.
pub fn angular_polytope<R: Rng>(
    rng: &mut R,
    axes: V3,
    n_facets: usize,
    roughness: f64,
) -> Polytope {
    let rot = rotation(rng);
    let planes: Vec<Plane> = (0..n_facets)
        .map(|_| {
            let n = unit(rng);
            // Support function of the rotated ellipsoid in direction n.
            let h = (0..3)
                .map(|k| (axes[k] * dot(rot[k], n)).powi(2))
                .sum::<f64>()
                .sqrt();
            Plane {
                n,
                d: h * (1.0 - roughness * rng.random::<f64>()),
            }
        })
        .collect();
    let r = axes.iter().cloned().fold(0.0, f64::max) * 1.01;
    Polytope::from_planes(&planes, [-r; 3], [r; 3])
}

/// A grain of unit-ish size centred near the origin. Returns the solid and whether it has a lobe.
pub fn random_grain<R: Rng>(rng: &mut R, lobe_probability: f64) -> Solid {
    // Sand-like form: EI, FI mostly 0.6-0.9 (Fujian sand, Sand Atlas Hostun/Ottawa ranges).
    let b = 0.6 + 0.3 * rng.random::<f64>();
    let c = b * (0.65 + 0.3 * rng.random::<f64>());
    let n_facets = 12 + rng.random_range(0..14);
    let main = angular_polytope(rng, [1.0, b, c], n_facets, 0.25);
    let mut parts = vec![main];
    if rng.random::<f64>() < lobe_probability {
        // A smaller lobe whose centre sits near the main part's surface: a knobbly grain with a
        // re-entrant groove where the two meet.
        let s = 0.45 + 0.2 * rng.random::<f64>();
        let dir = unit(rng);
        let nf = 10 + rng.random_range(0..6);
        let lobe = angular_polytope(rng, [s, s * 0.8, s * 0.7], nf, 0.2);
        // Move the lobe out until it overlaps the main part by a modest fraction.
        let mut t = 0.3;
        let mut chosen = None;
        while t < 1.2 {
            let l = lobe.translate(scale(dir, t));
            let v_int = parts[0].intersect(&l).moments().volume;
            let v_l = l.moments().volume;
            if v_int < 0.35 * v_l && v_int > 0.08 * v_l {
                chosen = Some(l);
            }
            if v_int < 0.08 * v_l {
                break;
            }
            t += 0.05;
        }
        if let Some(l) = chosen {
            parts.push(l);
        }
    }
    Solid { parts }
}
