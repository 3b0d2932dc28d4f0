//! Critical time step from each body's contact stiffness (PFC's scheme, with the full stiffness
//! matrices instead of scalar sums): for block i, `omega_t^2 = lambda_max(K_t) / m` and
//! `omega_r^2 = lambda_max(I^-1/2 K_r I^-1/2)`, where `K_t = sum S_c`,
//! `K_r = sum [r]x^T S_c [r]x` + bending/twist terms over its contacts (S_c = kn n n^T +
//! ks (1 - n n^T) at arm r), and `dt = s * min_i 1 / max(omega_t, omega_r)`. For one spring
//! this is `s sqrt(m / k)`; the leapfrog limit is `2 / omega` of the assembly's highest mode,
//! which for blocks between equal neighbours is at most `sqrt(2)` times the single-block
//! frequency, so `s <= 1` is safe.
//! Using the matrices rather than `sum kn |r|^2` matters for face bonds, whose normal force has
//! almost no lever arm: the scalar bound was ~3x too pessimistic on real grains.

use glam::{DMat3, DVec3};

/// Stiffness matrices of one body (world frame): translational (N/m) and rotational (N m/rad).
#[derive(Clone, Copy, Debug)]
pub struct BodyStiffness {
    /// Translational stiffness (N/m).
    pub k_trans: DMat3,
    /// Rotational stiffness (N m/rad).
    pub k_rot: DMat3,
}

impl Default for BodyStiffness {
    fn default() -> Self {
        BodyStiffness {
            k_trans: DMat3::ZERO,
            k_rot: DMat3::ZERO,
        }
    }
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

fn skew(r: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    )
}

impl BodyStiffness {
    /// Add a spring pair (normal kn, shear ks) acting at arm `r` from the centroid along `n`.
    pub fn add_spring(&mut self, n: DVec3, kn: f64, ks: f64, r: DVec3) {
        let s = outer(n, n) * kn + (DMat3::IDENTITY - outer(n, n)) * ks;
        let x = skew(r);
        self.k_trans += s;
        self.k_rot += x.transpose() * s * x;
    }
    /// Add a rotational spring `k` about axis `e` (bending, twisting).
    pub fn add_rot(&mut self, e: DVec3, k: f64) {
        self.k_rot += outer(e, e) * k;
    }
}

fn lambda_max(m: DMat3) -> f64 {
    let a = nalgebra::Matrix3::from_fn(|i, j| 0.5 * (m.col(j)[i] + m.col(i)[j]));
    a.symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(0.0, f64::max)
}

/// Time-step limit `1 / omega` of one body (s): `[translation, rotation]`. `rot` maps body to
/// world, `inertia` is the diagonal body inertia.
pub fn body_limits(mass: f64, inertia: DVec3, rot: DMat3, k: &BodyStiffness) -> [f64; 2] {
    let lt = lambda_max(k.k_trans) / mass;
    let kb = rot.transpose() * k.k_rot * rot;
    let d = DMat3::from_diagonal(inertia.recip().map(f64::sqrt));
    let lr = lambda_max(d * kb * d);
    [
        if lt > 0.0 {
            1.0 / lt.sqrt()
        } else {
            f64::INFINITY
        },
        if lr > 0.0 {
            1.0 / lr.sqrt()
        } else {
            f64::INFINITY
        },
    ]
}

/// Critical time step estimate (s): the smallest per-body limit.
pub fn critical_timestep(limits: &[[f64; 2]]) -> f64 {
    limits
        .iter()
        .map(|l| l[0].min(l[1]))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_spring_and_lever() {
        let mut k = BodyStiffness::default();
        k.add_spring(DVec3::X, 4.0, 1.0, DVec3::new(0.0, 2.0, 0.0));
        let l = body_limits(1.0, DVec3::ONE, DMat3::IDENTITY, &k);
        assert!((l[0] - 0.5).abs() < 1e-12); // sqrt(1 / 4)
                                             // Normal spring along x at arm 2 along y: rotation about z has stiffness kn r^2 = 16.
        assert!((l[1] - 0.25).abs() < 1e-12, "{l:?}");
        // A spring whose normal passes through the centroid adds only ks r^2 about the others.
        let mut k2 = BodyStiffness::default();
        k2.add_spring(DVec3::X, 4.0, 1.0, DVec3::new(2.0, 0.0, 0.0));
        let l2 = body_limits(1.0, DVec3::ONE, DMat3::IDENTITY, &k2);
        assert!((l2[1] - 0.5).abs() < 1e-12, "{l2:?}");
    }
}
