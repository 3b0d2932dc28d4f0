//! Leapfrog (velocity Verlet with half-step velocities, as PFC and YADE) for translation and
//! rotation. Rotation uses the world-frame angular momentum and the diagonal body inertia; the
//! orientation quaternion is advanced with the angular velocity at the mid-rotation (implicit
//! midpoint by one fixed-point pass), which keeps a torque-free body's kinetic energy and
//! angular momentum to second order, then normalised.

use crate::motion::damping::local_damping;
use glam::{DMat3, DQuat, DVec3};

/// Dynamic state of one rigid body.
#[derive(Clone, Copy, Debug)]
pub struct Body {
    /// Centroid position (m).
    pub x: DVec3,
    /// Orientation (body -> world).
    pub q: DQuat,
    /// Velocity at the last half step (m/s).
    pub v: DVec3,
    /// Angular momentum (world, kg m^2/s) and angular velocity (world, rad/s).
    pub l: DVec3,
    /// Angular velocity (world, rad/s).
    pub w: DVec3,
    /// Mass (kg).
    pub mass_kg: f64,
    /// Inverse principal moments of inertia (1/(kg m²)), body frame.
    pub inv_inertia: DVec3,
}

impl Body {
    /// A body at rest at `x` with orientation `q`, mass and principal moments of inertia.
    pub fn new(x: DVec3, q: DQuat, mass_kg: f64, inertia: DVec3) -> Body {
        Body {
            x,
            q,
            v: DVec3::ZERO,
            l: DVec3::ZERO,
            w: DVec3::ZERO,
            mass_kg,
            inv_inertia: inertia.recip(),
        }
    }

    /// Angular velocity for angular momentum `l` at orientation `q`: R I^-1 R^T L.
    #[inline]
    pub fn omega(&self, q: DQuat, l: DVec3) -> DVec3 {
        let r = DMat3::from_quat(q);
        r * (self.inv_inertia * (r.transpose() * l))
    }

    /// Kinetic energy (J).
    pub fn kinetic(&self) -> f64 {
        0.5 * self.mass_kg * self.v.length_squared() + 0.5 * self.l.dot(self.omega(self.q, self.l))
    }

    /// One leapfrog step under force `f` and torque `t` (world) with local damping `alpha`.
    #[inline]
    pub fn step(&mut self, f: DVec3, t: DVec3, dt: f64, alpha: f64) {
        let fd = local_damping(f, self.v, alpha);
        self.v += fd * (dt / self.mass_kg);
        self.x += self.v * dt;
        let td = local_damping(t, self.w, alpha);
        self.l += td * dt;
        let w0 = self.omega(self.q, self.l);
        let q_mid = (rot_exp(w0 * (0.5 * dt)) * self.q).normalize();
        let w_mid = self.omega(q_mid, self.l);
        self.q = (rot_exp(w_mid * dt) * self.q).normalize();
        self.w = w_mid;
    }
}

/// Quaternion of the rotation by rotation vector `r` (axis * angle).
#[inline]
pub fn rot_exp(r: DVec3) -> DQuat {
    let a2 = r.length_squared();
    if a2 < 1e-6 {
        // cos(a/2) and sin(a/2)/a by their series: a per-step rotation is ~1e-6 rad, and
        // sincos/sqrt/division dominated the integrator; the truncation error a^6 / 46080 is
        // below 1e-22 here.
        let w = 1.0 - a2 / 8.0 + a2 * a2 / 384.0;
        let s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0;
        return DQuat::from_xyzw(r.x * s, r.y * s, r.z * s, w);
    }
    let a = a2.sqrt();
    DQuat::from_axis_angle(r / a, a)
}

/// Rotation vector of a unit quaternion (shortest rotation).
#[inline]
pub fn rot_log(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s2 = v.length_squared();
    let inv_w = 1.0 / q.w;
    let x2 = s2 * inv_w * inv_w;
    if x2 < 1e-4 {
        // 2 atan(x) / s (x = s / w) by its series: bond rotations are tiny and atan2, sqrt and
        // divisions dominated the bond loop; the truncation error x^6 / 7 is below 1e-12
        // relative.
        return v * (2.0 * inv_w * (1.0 - x2 / 3.0 + x2 * x2 / 5.0));
    }
    let s = s2.sqrt();
    v * (2.0 * s.atan2(q.w) / s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_asymmetric_body_conserves_energy_and_momentum() {
        let mut b = Body::new(DVec3::ZERO, DQuat::IDENTITY, 2.0, DVec3::new(1.0, 2.0, 3.0));
        b.l = DVec3::new(0.3, 1.0, -0.2); // near the unstable middle axis: a hard case
        b.v = DVec3::new(1.0, -2.0, 0.5);
        b.w = b.omega(b.q, b.l);
        let e0 = b.kinetic();
        let dt = 1e-3;
        let mut emax: f64 = 0.0;
        for _ in 0..20_000 {
            b.step(DVec3::ZERO, DVec3::ZERO, dt, 0.0);
            emax = emax.max((b.kinetic() - e0).abs() / e0);
        }
        assert!(emax < 1e-4, "relative energy error {emax}");
        assert!((b.x - DVec3::new(1.0, -2.0, 0.5) * 20.0).length() < 1e-9);
        assert!((b.l - DVec3::new(0.3, 1.0, -0.2)).length() < 1e-15);
    }

    #[test]
    fn exp_log_roundtrip() {
        let r = DVec3::new(0.3, -0.2, 0.9);
        assert!((rot_log(rot_exp(r)) - r).length() < 1e-14);
        for r in [
            DVec3::new(1e-4, 2e-5, -3e-4),
            DVec3::new(6e-4, -7e-4, 2e-4),
            DVec3::new(1.2e-3, 0.0, 0.0),
            DVec3::new(0.012, 0.0, 0.011),
            DVec3::ZERO,
        ] {
            assert!(
                (rot_log(rot_exp(r)) - r).length() <= 1e-13 * r.length(),
                "{r:?}"
            );
        }
    }
}
