//! Linear frictional contact (PFC "linear" model): no tension, incremental shear, Coulomb cap.
//!
//! ```text
//! F_n = max(0, kn * overlap)
//! F_s <- F_s - ks * d(delta_s) ;  |F_s| > mu F_n  =>  F_s scaled to mu F_n
//! ```
//! The shear force is carried from step to step by the caller and must already be rotated into
//! the current contact plane.

use super::lane::{Lane, Vec3};
use glam::DVec3;

/// Result of one evaluation of the linear law.
#[derive(Clone, Copy, Debug, Default)]
pub struct LinearOut {
    /// Compressive normal force magnitude (N), >= 0.
    pub f_n: f64,
    /// Shear force on body B (N), in the contact plane.
    pub f_s: DVec3,
    /// True when the Coulomb limit was reached this step.
    pub sliding: bool,
    /// Elastic energy stored in the contact springs (J).
    pub energy_j: f64,
}

/// Evaluate the linear law. `overlap_m` > 0 means interpenetration; `dus_m` is the shear
/// displacement increment of B relative to A this step; `fs_prev` the previous shear force on
/// B, projected onto the current plane.
pub fn linear_contact(
    overlap_m: f64,
    dus_m: DVec3,
    fs_prev: DVec3,
    kn: f64,
    ks: f64,
    mu: f64,
) -> LinearOut {
    let o = linear_contact_lanes((), overlap_m, dus_m.into(), fs_prev.into(), kn, ks, mu);
    LinearOut {
        f_n: o.f_n,
        f_s: o.f_s.into(),
        sliding: o.sliding,
        energy_j: o.energy_j,
    }
}

/// [`LinearOut`] per lane.
#[derive(Clone, Copy)]
pub(crate) struct LinearLanes<L: Lane> {
    pub f_n: L,
    pub f_s: Vec3<L>,
    pub sliding: L::Mask,
    pub energy_j: L,
}

/// The law of the module docs on lanes, written once for [`linear_contact`] (`f64`) and the
/// bonds' AVX2 lanes: every output is zero where `overlap_m <= 0` (a NaN overlap goes on).
#[inline(always)]
pub(crate) fn linear_contact_lanes<L: Lane>(
    t: L::Token,
    overlap_m: L,
    dus_m: Vec3<L>,
    fs_prev: Vec3<L>,
    kn: L,
    ks: L,
    mu: L,
) -> LinearLanes<L> {
    let zero = L::splat(t, 0.0);
    let half = L::splat(t, 0.5);
    let on = overlap_m.not_le(zero);
    let f_n = kn * overlap_m;
    let f_s = fs_prev.sub(dus_m.scale(ks));
    let lim = mu * f_n;
    let mag = f_s.dot(f_s).sqrt();
    let sliding = mag.gt(lim);
    let scale = L::select(mag.gt(zero), lim / mag, zero);
    let f_s = Vec3::select(sliding, f_s.scale_r(scale), f_s);
    let energy_s = L::select(ks.gt(zero), half * f_s.dot(f_s) / ks, zero);
    let energy_j = half * f_n * overlap_m + energy_s;
    LinearLanes {
        f_n: L::select(on, f_n, zero),
        f_s: Vec3::select(on, f_s, Vec3::zero(t)),
        sliding: on & sliding,
        energy_j: L::select(on, energy_j, zero),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_shear_and_coulomb_cap() {
        // No tension.
        let o = linear_contact(-1e-6, DVec3::X * 1e-6, DVec3::ZERO, 1e5, 4e4, 0.5);
        assert_eq!(o.f_n, 0.0);
        assert_eq!(o.f_s, DVec3::ZERO);
        // Elastic: F_n = 1e5 * 2e-6 = 0.2 N; F_s = -4e4 * 1e-6 = -0.04 N < 0.1 N cap.
        let o = linear_contact(2e-6, DVec3::X * 1e-6, DVec3::ZERO, 1e5, 4e4, 0.5);
        assert!((o.f_n - 0.2).abs() < 1e-15);
        assert!((o.f_s.x + 0.04).abs() < 1e-15 && !o.sliding);
        // Incremental: another 2e-6 of slip adds -0.08 -> -0.12, capped at mu F_n = 0.1.
        let o2 = linear_contact(2e-6, DVec3::X * 2e-6, o.f_s, 1e5, 4e4, 0.5);
        assert!((o2.f_s.x + 0.1).abs() < 1e-15 && o2.sliding);
        // Energy: 0.5 kn d^2 + 0.5 Fs^2 / ks.
        assert!((o.energy_j - (0.5 * 1e5 * 4e-12 + 0.5 * 0.04f64.powi(2) / 4e4)).abs() < 1e-20);
    }
}
