//! Linear parallel bond (PFC semantics, `shared/design/dem.md`).
//!
//! The bond is an elastic interface of cross-section `A`, second moments `I1, I2` (principal,
//! in-plane) and polar moment `J`, glued to both blocks when the bond is made (no prestress):
//!
//! ```text
//! F_n  = kn_bar A delta_n          (tension positive)      F_s = -ks_bar A delta_s
//! M_t  = -ks_bar J theta_t                                  M_b = -kn_bar I theta_b  (per axis)
//! sigma = F_n / A + beta * sigma_bend      sigma_bend = |M_b| R / I  (disc),  max over vertices (face)
//! tau   = |F_s| / A + beta * |M_t| R_t / J
//! tension break if sigma >= sigma_c (checked first), else shear break if
//! tau >= c - sigma_avg tan(phi), sigma_avg = min(F_n / A, sigma_c)
//! ```
//!
//! The relative displacement and rotation are evaluated in total form from the poses of the two
//! blocks in block A's frame (see `run`): for the small strains a bond survives (sigma_c / E_bar
//! ~ 1.5 %) this equals PFC's incremental update, and it conserves energy exactly, does not
//! drift, and is objective under rigid rotation of the pair.

use glam::DVec3;

/// Which way a bond failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BreakMode {
    /// The normal stress reached the tensile strength.
    Tension,
    /// The shear stress reached the Mohr-Coulomb shear strength.
    Shear,
}

/// The extreme fibres of the bond section, for the bending and twisting stresses.
#[derive(Clone, Debug)]
pub enum Fibres {
    /// A disc of radius R (pfc mode): sigma_bend = |M_b| R / I, tau_twist = |M_t| R / J.
    Disc {
        /// Disc radius R (m).
        radius_m: f64,
    },
    /// Polygon vertices relative to the centroid in the principal (e1, e2) basis (face mode).
    Polygon {
        /// Vertices (e1, e2) relative to the centroid (m).
        pts: Vec<[f64; 2]>,
        /// Largest vertex distance from the centroid (m), the twisting fibre.
        r_max_m: f64,
    },
}

/// Section and stiffness of one bond, in the frame where `n, e1, e2` are given.
#[derive(Clone, Debug)]
pub struct BondSection {
    /// Section area A (m²).
    pub area_m2: f64,
    /// Second moment for bending about e1 (m^4).
    pub i1_m4: f64,
    /// Second moment for bending about e2 (m^4).
    pub i2_m4: f64,
    /// Polar moment (m^4).
    pub j_m4: f64,
    /// Where the extreme fibres are.
    pub fibres: Fibres,
    /// Normal stiffness per unit area kn_bar (Pa/m) and shear ks_bar.
    pub kn_pa_m: f64,
    /// Shear stiffness per unit area ks_bar (Pa/m).
    pub ks_pa_m: f64,
}

/// Strength parameters of a bond.
#[derive(Clone, Copy, Debug)]
pub struct BondStrength {
    /// Tensile strength sigma_c (Pa).
    pub tensile_pa: f64,
    /// Cohesion c (Pa).
    pub cohesion_pa: f64,
    /// Tangent of the friction angle of the shear strength.
    pub tan_phi: f64,
    /// Moment contribution factor (PFC's pb_mcf) of the bending and twisting stresses.
    pub beta: f64,
}

/// Relative kinematics of B with respect to A in the bond frame (n: A -> B).
#[derive(Clone, Copy, Debug, Default)]
pub struct BondKinematics {
    /// Normal opening (m), positive = separation.
    pub delta_n: f64,
    /// Shear displacement (m): components along e1, e2.
    pub delta_s: [f64; 2],
    /// Twist about n (rad).
    pub theta_t: f64,
    /// Bending rotation components about e1, e2 (rad).
    pub theta_b: [f64; 2],
}

/// Bond force and moment on block B (components in the n, e1, e2 frame), stresses and the
/// failure decision.
#[derive(Clone, Copy, Debug, Default)]
pub struct BondOut {
    /// Normal force, tension positive (N). The force on B along n is `-f_n`.
    pub f_n: f64,
    /// Shear force on B along e1, e2 (N).
    pub f_s: [f64; 2],
    /// Twisting moment on B about n (N m).
    pub m_t: f64,
    /// Bending moment on B about e1, e2 (N m).
    pub m_b: [f64; 2],
    /// Largest normal stress of the section (Pa).
    pub sigma_pa: f64,
    /// Largest shear stress of the section (Pa).
    pub tau_pa: f64,
    /// How the bond failed this step, if it did.
    pub broken: Option<BreakMode>,
    /// Elastic energy stored in the bond (J).
    pub energy_j: f64,
}

/// Evaluate the linear parallel bond for the given kinematics (see module docs).
pub fn parallel_bond(k: &BondKinematics, s: &BondSection, st: &BondStrength) -> BondOut {
    let (c, pts) = SectionConsts::of(s);
    parallel_bond_consts(k, &c, pts, st)
}

/// The scalars of a [`BondSection`] without its polygon, so that the force loop can keep them
/// packed next to the other per-bond constants (the polygon vertices live in one flat table).
#[derive(Clone, Copy, Debug)]
pub struct SectionConsts {
    /// Section area (m²).
    pub area_m2: f64,
    /// Second moment about e1 (m⁴).
    pub i1_m4: f64,
    /// Second moment about e2 (m⁴).
    pub i2_m4: f64,
    /// Polar moment (m⁴).
    pub j_m4: f64,
    /// Normal stiffness per unit area (Pa/m).
    pub kn_pa_m: f64,
    /// Shear stiffness per unit area (Pa/m).
    pub ks_pa_m: f64,
    /// Disc radius (disc) or largest vertex distance from the centroid (polygon).
    pub r_m: f64,
    /// The extreme bending fibre is on a disc of radius `r_m` (else at a polygon vertex).
    pub disc: bool,
}

impl SectionConsts {
    /// The scalars of `s` and its polygon vertices (empty for a disc).
    pub fn of(s: &BondSection) -> (SectionConsts, &[[f64; 2]]) {
        let (r_m, disc, pts): (f64, bool, &[[f64; 2]]) = match &s.fibres {
            Fibres::Disc { radius_m } => (*radius_m, true, &[]),
            Fibres::Polygon { pts, r_max_m } => (*r_max_m, false, pts),
        };
        (
            SectionConsts {
                area_m2: s.area_m2,
                i1_m4: s.i1_m4,
                i2_m4: s.i2_m4,
                j_m4: s.j_m4,
                kn_pa_m: s.kn_pa_m,
                ks_pa_m: s.ks_pa_m,
                r_m,
                disc,
            },
            pts,
        )
    }
}

/// [`parallel_bond`] on the section's scalars and polygon vertices `pts` (ignored for a disc).
#[inline(always)]
pub fn parallel_bond_consts(
    k: &BondKinematics,
    s: &SectionConsts,
    pts: &[[f64; 2]],
    st: &BondStrength,
) -> BondOut {
    let kn_a = s.kn_pa_m * s.area_m2;
    let ks_a = s.ks_pa_m * s.area_m2;
    let f_n = kn_a * k.delta_n;
    let f_s = [-ks_a * k.delta_s[0], -ks_a * k.delta_s[1]];
    let m_t = -s.ks_pa_m * s.j_m4 * k.theta_t;
    let m_b = [
        -s.kn_pa_m * s.i1_m4 * k.theta_b[0],
        -s.kn_pa_m * s.i2_m4 * k.theta_b[1],
    ];
    let (sigma_bend, tau_twist) = if s.disc {
        let mb = (m_b[0] * m_b[0] + m_b[1] * m_b[1]).sqrt();
        (mb * s.r_m / s.i1_m4, m_t.abs() * s.r_m / s.j_m4)
    } else {
        // Normal stress of bending at fibre (p1, p2): moment about e1 strains fibres by their
        // e2 coordinate and vice versa; the extreme over a convex section is at a vertex.
        let (k1, k2) = (m_b[0] / s.i1_m4, m_b[1] / s.i2_m4);
        let mut sb: f64 = 0.0;
        for p in pts {
            sb = sb.max((k1 * p[1] - k2 * p[0]).abs());
        }
        (sb, m_t.abs() * s.r_m / s.j_m4)
    };
    let fs_mag = (f_s[0] * f_s[0] + f_s[1] * f_s[1]).sqrt();
    let inv_a = 1.0 / s.area_m2;
    let sigma = f_n * inv_a + st.beta * sigma_bend;
    let tau = fs_mag * inv_a + st.beta * tau_twist;
    let broken = if sigma >= st.tensile_pa {
        Some(BreakMode::Tension)
    } else {
        let sigma_avg = (f_n * inv_a).min(st.tensile_pa);
        let tau_c = st.cohesion_pa - sigma_avg * st.tan_phi;
        if tau >= tau_c {
            Some(BreakMode::Shear)
        } else {
            None
        }
    };
    let energy_j = 0.5
        * (kn_a * k.delta_n * k.delta_n
            + ks_a * (k.delta_s[0] * k.delta_s[0] + k.delta_s[1] * k.delta_s[1])
            + s.ks_pa_m * s.j_m4 * k.theta_t * k.theta_t
            + s.kn_pa_m
                * (s.i1_m4 * k.theta_b[0] * k.theta_b[0] + s.i2_m4 * k.theta_b[1] * k.theta_b[1]));
    BondOut {
        f_n,
        f_s,
        m_t,
        m_b,
        sigma_pa: sigma,
        tau_pa: tau,
        broken,
        energy_j,
    }
}

/// Disc section of radius `r` (pfc mode).
pub fn disc_section(r: f64, kn_pa_m: f64, ks_pa_m: f64) -> BondSection {
    let i = std::f64::consts::PI * r.powi(4) / 4.0;
    BondSection {
        area_m2: std::f64::consts::PI * r * r,
        i1_m4: i,
        i2_m4: i,
        j_m4: 2.0 * i,
        fibres: Fibres::Disc { radius_m: r },
        kn_pa_m,
        ks_pa_m,
    }
}

/// Convenience: a 3-vector from frame components.
pub fn frame_vec(n: DVec3, e1: DVec3, e2: DVec3, c: [f64; 3]) -> DVec3 {
    n * c[0] + e1 * c[1] + e2 * c[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strength() -> BondStrength {
        BondStrength {
            tensile_pa: 29e6,
            cohesion_pa: 28.5e6,
            tan_phi: 0.0,
            beta: 1.0,
        }
    }

    /// Square face of side a: A = a^2, I = a^4 / 12, J = a^4 / 6, extreme fibres at the corners.
    fn square(a: f64) -> BondSection {
        let h = a / 2.0;
        BondSection {
            area_m2: a * a,
            i1_m4: a.powi(4) / 12.0,
            i2_m4: a.powi(4) / 12.0,
            j_m4: a.powi(4) / 6.0,
            fibres: Fibres::Polygon {
                pts: vec![[h, h], [-h, h], [-h, -h], [h, -h]],
                r_max_m: h * 2f64.sqrt(),
            },
            kn_pa_m: 1.9e9 / 1e-4,
            ks_pa_m: 1.9e9 / 1e-4 / 2.5,
        }
    }

    /// Find the load factor at which a monotonic load path first breaks (bisection).
    fn break_at(f: impl Fn(f64) -> BondKinematics, s: &BondSection) -> (f64, BondOut) {
        let (mut lo, mut hi) = (0.0, 1.0);
        while parallel_bond(&f(hi), s, &strength()).broken.is_none() {
            hi *= 2.0;
        }
        for _ in 0..200 {
            let m = 0.5 * (lo + hi);
            if parallel_bond(&f(m), s, &strength()).broken.is_some() {
                hi = m
            } else {
                lo = m
            }
        }
        (hi, parallel_bond(&f(hi), s, &strength()))
    }

    #[test]
    fn pure_tension_breaks_at_sigma_c_a() {
        let s = square(1e-4);
        let k = BondKinematics {
            delta_n: 1e-7,
            ..Default::default()
        };
        let o = parallel_bond(&k, &s, &strength());
        // F = kn_bar A delta.
        assert!((o.f_n - 1.9e13 * 1e-8 * 1e-7).abs() < 1e-9);
        let (_, o) = break_at(
            |x| BondKinematics {
                delta_n: x * 1e-9,
                ..Default::default()
            },
            &s,
        );
        assert_eq!(o.broken, Some(BreakMode::Tension));
        assert!((o.f_n - 29e6 * 1e-8).abs() < 1e-9 * 29e6 * 1e-8);
    }

    #[test]
    fn pure_shear_breaks_at_c_a() {
        let s = square(1e-4);
        let (_, o) = break_at(
            |x| BondKinematics {
                delta_s: [x * 1e-9, 0.0],
                ..Default::default()
            },
            &s,
        );
        assert_eq!(o.broken, Some(BreakMode::Shear));
        assert!(((-o.f_s[0]) - 28.5e6 * 1e-8).abs() < 1e-9 * 28.5e6 * 1e-8);
    }

    #[test]
    fn pure_bending_breaks_at_sigma_c_i_over_r() {
        let a: f64 = 1e-4;
        let s = square(a);
        let (_, o) = break_at(
            |x| BondKinematics {
                theta_b: [x * 1e-6, 0.0],
                ..Default::default()
            },
            &s,
        );
        assert_eq!(o.broken, Some(BreakMode::Tension));
        let i = a.powi(4) / 12.0;
        let m_exp = 29e6 * i / (a / 2.0);
        assert!((o.m_b[0].abs() - m_exp).abs() < 1e-9 * m_exp);
        // Disc: M = sigma_c I / R.
        let d = disc_section(5e-5, 1.9e13, 1.9e13 / 2.5);
        let (_, o) = break_at(
            |x| BondKinematics {
                theta_b: [0.6 * x * 1e-6, 0.8 * x * 1e-6],
                ..Default::default()
            },
            &d,
        );
        let mb = (o.m_b[0].powi(2) + o.m_b[1].powi(2)).sqrt();
        let m_exp = 29e6 * d.i1_m4 / 5e-5;
        assert!((mb - m_exp).abs() < 1e-9 * m_exp);
    }

    #[test]
    fn pure_twist_breaks_at_c_j_over_r() {
        let d = disc_section(5e-5, 1.9e13, 1.9e13 / 2.5);
        let (_, o) = break_at(
            |x| BondKinematics {
                theta_t: x * 1e-6,
                ..Default::default()
            },
            &d,
        );
        assert_eq!(o.broken, Some(BreakMode::Shear));
        let m_exp = 28.5e6 * d.j_m4 / 5e-5;
        assert!((o.m_t.abs() - m_exp).abs() < 1e-9 * m_exp);
    }

    #[test]
    fn friction_angle_and_compression_raise_shear_strength() {
        let s = square(1e-4);
        let st = BondStrength {
            tan_phi: 0.5,
            ..strength()
        };
        // Compression of 10 MPa raises the shear strength to 28.5 + 5 = 33.5 MPa.
        let dn = -10e6 / s.kn_pa_m;
        let ks_a = s.ks_pa_m * s.area_m2;
        let just_below = 33.4e6 * s.area_m2 / ks_a;
        let o = parallel_bond(
            &BondKinematics {
                delta_n: dn,
                delta_s: [just_below, 0.0],
                ..Default::default()
            },
            &s,
            &st,
        );
        assert_eq!(o.broken, None);
        let just_above = 33.6e6 * s.area_m2 / ks_a;
        let o = parallel_bond(
            &BondKinematics {
                delta_n: dn,
                delta_s: [just_above, 0.0],
                ..Default::default()
            },
            &s,
            &st,
        );
        assert_eq!(o.broken, Some(BreakMode::Shear));
    }
}
