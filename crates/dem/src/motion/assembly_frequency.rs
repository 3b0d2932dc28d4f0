//! Highest natural frequency of the bonded assembly, for the critical time step.
//!
//! PFC's scheme (`timestep`) bounds each body's frequency with its neighbours held fixed,
//! `omega_i^2 = lambda_max(K_ii) / m_i`, and takes `dt = s / max omega_i`. The stability limit
//! of leapfrog is `2 / omega_max` of the assembly's highest mode, and `omega_max` lies between
//! `max omega_i` and about `sqrt(2) max omega_i`, so that scheme runs at a step 1.4 to 2 times
//! smaller than needed (on sand_finer.stl at 500 cells, runs stayed stable up to 1.6 times
//! PFC's limit and blew up at 2.0). This module computes `omega_max^2 = lambda_max(M^-1/2 K
//! M^-1/2)` itself, by power iteration on the 6-DOF rigid-body stiffness of the bond springs
//! (the usual "global estimate" of explicit finite-element codes; Belytschko, Liu & Moran,
//! *Nonlinear Finite Elements for Continua and Structures*, 2000, section 6.2).
//!
//! The operator: a spring between bodies A and B at point c with translational stiffness
//! `Kt` and rotational stiffness `Kr` (world frame) gives, for displacements `u` and small
//! rotations `phi`, the relative motion `D = (u_B + phi_B x r_B) - (u_A + phi_A x r_A)`
//! (`r = c - x`), the force `f = Kt D` and moment `m = Kr (phi_B - phi_A)`; `K q` gathers
//! `(f, r_B x f + m)` on B and the opposite on A.

use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mass properties of one rigid body.
#[derive(Clone, Copy, Debug)]
pub struct BodyMass {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Principal moments of inertia (kg m^2) and the body-to-world rotation of their axes.
    pub inertia_kg_m2: DVec3,
    /// Body-to-world rotation of the principal axes.
    pub rot: DMat3,
    /// Centroid (m).
    pub x_m: DVec3,
}

/// A linear spring between two bodies (indices into the body list).
#[derive(Clone, Copy, Debug)]
pub struct Link {
    /// First body.
    pub a: usize,
    /// Second body.
    pub b: usize,
    /// Point of action (m).
    pub point_m: DVec3,
    /// Translational (N/m) and rotational (N m/rad) stiffness matrices, world frame.
    pub k_trans: DMat3,
    /// Rotational stiffness matrix (N m/rad), world frame.
    pub k_rot: DMat3,
}

/// `lambda_max` of `M^-1/2 K M^-1/2` (rad^2/s^2) by power iteration, and the iterations used.
/// Stops when the Rayleigh quotient changes by less than `rel_tol` between iterations (at
/// most `max_iter`). The Rayleigh quotient approaches `lambda_max` from below; callers keep a
/// safety factor. Deterministic (fixed start vector, serial sums).
pub fn lambda_max(
    bodies: &[BodyMass],
    links: &[Link],
    rel_tol: f64,
    max_iter: usize,
) -> (f64, usize) {
    let n = bodies.len();
    if n == 0 || links.is_empty() {
        return (0.0, 0);
    }
    // M^-1/2 for translation and rotation of each body.
    let inv_sqrt_m: Vec<f64> = bodies.iter().map(|b| 1.0 / b.mass_kg.sqrt()).collect();
    let inv_sqrt_i: Vec<DMat3> = bodies
        .iter()
        .map(|b| {
            b.rot * DMat3::from_diagonal(b.inertia_kg_m2.recip().map(f64::sqrt)) * b.rot.transpose()
        })
        .collect();
    let apply = |x: &[(DVec3, DVec3)], y: &mut [(DVec3, DVec3)]| {
        for v in y.iter_mut() {
            *v = (DVec3::ZERO, DVec3::ZERO);
        }
        // q = M^-1/2 x, then K q, then M^-1/2 (K q).
        let q = |i: usize| (x[i].0 * inv_sqrt_m[i], inv_sqrt_i[i] * x[i].1);
        for l in links {
            let (ua, pa) = q(l.a);
            let (ub, pb) = q(l.b);
            let ra = l.point_m - bodies[l.a].x_m;
            let rb = l.point_m - bodies[l.b].x_m;
            let d = (ub + pb.cross(rb)) - (ua + pa.cross(ra));
            let f = l.k_trans * d;
            let m = l.k_rot * (pb - pa);
            y[l.b].0 += f;
            y[l.b].1 += rb.cross(f) + m;
            y[l.a].0 -= f;
            y[l.a].1 -= ra.cross(f) + m;
        }
        for (i, v) in y.iter_mut().enumerate() {
            *v = (v.0 * inv_sqrt_m[i], inv_sqrt_i[i] * v.1);
        }
    };
    let dot = |a: &[(DVec3, DVec3)], b: &[(DVec3, DVec3)]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(u, v)| u.0.dot(v.0) + u.1.dot(v.1))
            .sum()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let mut r = || {
        DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
    };
    let mut x: Vec<(DVec3, DVec3)> = (0..n).map(|_| (r(), r())).collect();
    let norm = dot(&x, &x).sqrt();
    for v in x.iter_mut() {
        *v = (v.0 / norm, v.1 / norm);
    }
    let mut y = vec![(DVec3::ZERO, DVec3::ZERO); n];
    let mut lambda = 0.0;
    for it in 1..=max_iter {
        apply(&x, &mut y);
        let l_new = dot(&x, &y);
        let ny = dot(&y, &y).sqrt();
        if !(ny > 0.0) {
            return (0.0, it);
        }
        for (xi, yi) in x.iter_mut().zip(&y) {
            *xi = (yi.0 / ny, yi.1 / ny);
        }
        if it > 1 && (l_new - lambda).abs() <= rel_tol * l_new {
            return (l_new, it);
        }
        lambda = l_new;
    }
    (lambda, max_iter)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point_body(m: f64, x: DVec3) -> BodyMass {
        BodyMass {
            mass_kg: m,
            inertia_kg_m2: DVec3::splat(1e-6 * m),
            rot: DMat3::IDENTITY,
            x_m: x,
        }
    }

    /// Two equal masses on a spring along x through their centroids: the highest mode is the
    /// relative one, omega^2 = 2 k / m (translation), unless a rotation is stiffer.
    #[test]
    fn two_masses_on_a_spring() {
        let (m, k) = (2.0, 50.0);
        let b = [point_body(m, DVec3::ZERO), point_body(m, DVec3::X)];
        let kt = DMat3::from_diagonal(DVec3::new(k, 0.0, 0.0));
        let l = [Link {
            a: 0,
            b: 1,
            point_m: DVec3::new(0.5, 0.0, 0.0),
            k_trans: kt,
            k_rot: DMat3::ZERO,
        }];
        let (lam, _) = lambda_max(&b, &l, 1e-12, 10_000);
        assert!((lam - 2.0 * k / m).abs() < 1e-9 * lam, "{lam}");
    }

    /// A chain of N equal masses joined by N-1 springs (free ends): lambda_max =
    /// 2 k / m (1 + cos(pi / N)), the textbook result of the free-free lattice.
    #[test]
    fn chain_of_masses() {
        let (m, k, n) = (1.0, 4.0, 12);
        let b: Vec<BodyMass> = (0..n)
            .map(|i| point_body(m, DVec3::new(i as f64, 0.0, 0.0)))
            .collect();
        let kt = DMat3::from_diagonal(DVec3::new(k, 0.0, 0.0));
        let l: Vec<Link> = (0..n - 1)
            .map(|i| Link {
                a: i,
                b: i + 1,
                point_m: DVec3::new(i as f64 + 0.5, 0.0, 0.0),
                k_trans: kt,
                k_rot: DMat3::ZERO,
            })
            .collect();
        let (lam, _) = lambda_max(&b, &l, 1e-14, 100_000);
        let exact = 2.0 * k / m * (1.0 + (std::f64::consts::PI / n as f64).cos());
        assert!((lam - exact).abs() < 1e-6 * exact, "{lam} vs {exact}");
        // The per-body bound (neighbours fixed) is 2 k / m: the assembly's is ~2x higher.
        assert!(lam > 1.9 * 2.0 * k / m);
    }

    /// A rotational spring between two bodies with inertia I: omega^2 = 2 kr / I.
    #[test]
    fn torsion_pair() {
        let b = [
            BodyMass {
                mass_kg: 1.0,
                inertia_kg_m2: DVec3::new(3.0, 2.0, 0.5),
                rot: DMat3::IDENTITY,
                x_m: DVec3::ZERO,
            },
            BodyMass {
                mass_kg: 1.0,
                inertia_kg_m2: DVec3::new(3.0, 2.0, 0.5),
                rot: DMat3::IDENTITY,
                x_m: DVec3::ZERO,
            },
        ];
        let l = [Link {
            a: 0,
            b: 1,
            point_m: DVec3::ZERO,
            k_trans: DMat3::ZERO,
            k_rot: DMat3::from_diagonal(DVec3::new(0.0, 0.0, 7.0)),
        }];
        let (lam, _) = lambda_max(&b, &l, 1e-12, 10_000);
        assert!((lam - 2.0 * 7.0 / 0.5).abs() < 1e-9 * lam, "{lam}");
    }
}
