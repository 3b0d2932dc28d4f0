//! Critical time step from each body's summed contact stiffness (PFC's scheme):
//! `dt = s * min_i min(sqrt(m_i / k_t,i), sqrt(I_min,i / k_r,i))`. With the leapfrog the true
//! limit of a single spring is `2 sqrt(m / k)`, and of a chain of equal springs
//! `sqrt(2) sqrt(m / k_sum)`, so `s <= 1` is safe for any assembly of springs.

/// Per-body stiffness sums (N/m and N m/rad).
#[derive(Clone, Copy, Debug, Default)]
pub struct BodyStiffness {
    pub k_trans: f64,
    pub k_rot: f64,
}

/// Critical time step estimate (s) for bodies of `mass` / `inertia_min` and stiffness sums.
pub fn critical_timestep(mass: &[f64], inertia_min: &[f64], k: &[BodyStiffness]) -> f64 {
    let mut dt = f64::INFINITY;
    for i in 0..mass.len() {
        if k[i].k_trans > 0.0 {
            dt = dt.min((mass[i] / k[i].k_trans).sqrt());
        }
        if k[i].k_rot > 0.0 {
            dt = dt.min((inertia_min[i] / k[i].k_rot).sqrt());
        }
    }
    dt
}
