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

use super::lane::Lane;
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

/// Relative kinematics of B with respect to A in the bond frame (n: A -> B), one value per
/// lane (`f64`: one bond).
#[derive(Clone, Copy, Debug, Default)]
pub struct BondKinematics<L = f64> {
    /// Normal opening (m), positive = separation.
    pub delta_n: L,
    /// Shear displacement (m): components along e1, e2.
    pub delta_s: [L; 2],
    /// Twist about n (rad).
    pub theta_t: L,
    /// Bending rotation components about e1, e2 (rad).
    pub theta_b: [L; 2],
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

/// The section, stiffness and strength of a bond as the law reads them, one value per lane
/// (one bond for `f64`, four for the vector lanes of `bonds::lanes`).
#[derive(Clone, Copy)]
pub(crate) struct PbConsts<L: Lane> {
    pub area: L,
    /// `1 / area`, the one IEEE value both builds divide by.
    pub inv_area: L,
    pub kn: L,
    pub ks: L,
    pub i1: L,
    pub i2: L,
    pub j: L,
    /// Disc radius or largest vertex distance (the twisting fibre).
    pub r: L,
    pub beta: L,
    pub tensile: L,
    pub cohesion: L,
    pub tan_phi: L,
    /// Disc section (else polygon).
    pub disc: L::Mask,
}

impl PbConsts<f64> {
    /// The constants of one bond.
    #[inline(always)]
    pub(crate) fn of(s: &SectionConsts, st: &BondStrength) -> PbConsts<f64> {
        PbConsts {
            area: s.area_m2,
            inv_area: 1.0 / s.area_m2,
            kn: s.kn_pa_m,
            ks: s.ks_pa_m,
            i1: s.i1_m4,
            i2: s.i2_m4,
            j: s.j_m4,
            r: s.r_m,
            beta: st.beta,
            tensile: st.tensile_pa,
            cohesion: st.cohesion_pa,
            tan_phi: st.tan_phi,
            disc: s.disc,
        }
    }
}

/// The elastic part of the parallel bond law and the stresses of its failure test, except
/// the polygon's extreme bending fibre (a maximum over vertices, see [`bending_stress`]).
#[derive(Clone, Copy)]
pub(crate) struct PbElastic<L> {
    /// Normal force, tension positive (N).
    pub f_n: L,
    /// Shear force on B along e1, e2 (N).
    pub f_s: [L; 2],
    /// Twisting moment on B (N m).
    pub m_t: L,
    /// Bending moment on B about e1, e2 (N m).
    pub m_b: [L; 2],
    /// `F_n / A` (Pa).
    pub sigma_n: L,
    /// `|F_s| / A + beta |M_t| R / J` (Pa).
    pub tau: L,
    /// Shear strength `c - min(F_n / A, sigma_c) tan(phi)` (Pa).
    pub tau_c: L,
    /// `(M_b1 / I1, M_b2 / I2)`: the bending stress at fibre `p` is `|k1 p2 - k2 p1|`.
    pub k: [L; 2],
    /// The disc's bending stress `|M_b| R / I` (Pa); zero when no lane is a disc.
    pub disc_bend: L,
    /// Elastic energy stored in the bond (J).
    pub energy: L,
}

/// The law of the module docs on lanes: forces, moments, energy and every stress but the
/// polygon's bending fibre. Written once for [`parallel_bond_consts`] (`f64`) and the AVX2
/// lanes, which therefore agree bit for bit.
#[inline(always)]
pub(crate) fn parallel_bond_elastic<L: Lane>(
    t: L::Token,
    k: &BondKinematics<L>,
    s: &PbConsts<L>,
) -> PbElastic<L> {
    let kn_a = s.kn * s.area;
    let ks_a = s.ks * s.area;
    let f_n = kn_a * k.delta_n;
    let f_s = [-ks_a * k.delta_s[0], -ks_a * k.delta_s[1]];
    let m_t = -s.ks * s.j * k.theta_t;
    let m_b = [-s.kn * s.i1 * k.theta_b[0], -s.kn * s.i2 * k.theta_b[1]];
    let tau_twist = m_t.abs() * s.r / s.j;
    // Only where some lane is a disc: the face sections of most models never need it.
    let disc_bend = if L::any(s.disc) {
        (m_b[0] * m_b[0] + m_b[1] * m_b[1]).sqrt() * s.r / s.i1
    } else {
        L::splat(t, 0.0)
    };
    let k_bend = [m_b[0] / s.i1, m_b[1] / s.i2];
    let fs_mag = (f_s[0] * f_s[0] + f_s[1] * f_s[1]).sqrt();
    let sigma_n = f_n * s.inv_area;
    let tau = fs_mag * s.inv_area + s.beta * tau_twist;
    let tau_c = s.cohesion - sigma_n.min(s.tensile) * s.tan_phi;
    let half = L::splat(t, 0.5);
    let energy = half
        * (kn_a * k.delta_n * k.delta_n
            + ks_a * (k.delta_s[0] * k.delta_s[0] + k.delta_s[1] * k.delta_s[1])
            + s.ks * s.j * k.theta_t * k.theta_t
            + s.kn * (s.i1 * k.theta_b[0] * k.theta_b[0] + s.i2 * k.theta_b[1] * k.theta_b[1]));
    PbElastic {
        f_n,
        f_s,
        m_t,
        m_b,
        sigma_n,
        tau,
        tau_c,
        k: k_bend,
        disc_bend,
        energy,
    }
}

/// Whether a bond may fail this step, decided without the polygon's vertex loop: the extreme
/// bending fibre is bounded by `|k| r_bound` (Cauchy-Schwarz, `|k1 p2 - k2 p1| <= |k| |p|`,
/// with a relative margin of 1e-9 for rounding; `r_bound` bounds every vertex distance), and
/// is exact for a disc. False only where [`failure`] of the exact stress is `None`; a NaN
/// counts as "may fail", so that the exact test sees it. The AVX2 lanes run the vertex loop
/// only where this is true.
#[inline(always)]
pub(crate) fn may_fail<L: Lane>(
    t: L::Token,
    e: &PbElastic<L>,
    s: &PbConsts<L>,
    r_bound: L,
) -> L::Mask {
    let [k1, k2] = e.k;
    let bound = (k1 * k1 + k2 * k2).sqrt() * r_bound * L::splat(t, 1.0 + 1e-9);
    let sigma_hi = e.sigma_n + s.beta * L::select(s.disc, e.disc_bend, bound);
    sigma_hi.not_lt(s.tensile) | e.tau.ge(e.tau_c)
}

/// The largest bending stress of one bond's section: the disc's, or the maximum over the
/// polygon's vertices `pts` (the extreme of a linear field over a convex section is at a
/// vertex; a moment about e1 strains fibres by their e2 coordinate and vice versa).
#[inline(always)]
pub(crate) fn bending_stress(disc: bool, disc_bend: f64, k: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    if disc {
        return disc_bend;
    }
    let mut sb: f64 = 0.0;
    for p in pts {
        sb = sb.max((k[0] * p[1] - k[1] * p[0]).abs());
    }
    sb
}

/// The failure decision of one bond from its largest normal stress `sigma`: tension is
/// checked first, then shear against `tau_c`.
#[inline(always)]
pub(crate) fn failure(sigma: f64, tau: f64, tau_c: f64, tensile: f64) -> Option<BreakMode> {
    if sigma >= tensile {
        Some(BreakMode::Tension)
    } else if tau >= tau_c {
        Some(BreakMode::Shear)
    } else {
        None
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
    let e = parallel_bond_elastic((), k, &PbConsts::of(s, st));
    let sigma = e.sigma_n + st.beta * bending_stress(s.disc, e.disc_bend, e.k, pts);
    BondOut {
        f_n: e.f_n,
        f_s: e.f_s,
        m_t: e.m_t,
        m_b: e.m_b,
        sigma_pa: sigma,
        tau_pa: e.tau,
        broken: failure(sigma, e.tau, e.tau_c, st.tensile_pa),
        energy_j: e.energy,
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

    /// The lanes' cheap test never clears a bond the exact test breaks, and clears most of
    /// those far from failure (else it would be useless), on random loads of a square face.
    #[test]
    fn may_fail_bounds_the_exact_failure() {
        use rand::{Rng, SeedableRng};
        let a = 1e-4;
        let s = square(a);
        let (c, pts) = SectionConsts::of(&s);
        let r_bound = (a / 2.0) * 2f64.sqrt() * (1.0 + 1e-12);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut broken, mut cleared) = (0, 0);
        for _ in 0..20_000 {
            let mut r = |x: f64| rng.random_range(-x..x);
            let k = BondKinematics {
                delta_n: r(2e-6),
                delta_s: [r(4e-6), r(4e-6)],
                theta_t: r(0.05),
                theta_b: [r(0.03), r(0.03)],
            };
            let exact = parallel_bond_consts(&k, &c, pts, &strength());
            let e = parallel_bond_elastic((), &k, &PbConsts::of(&c, &strength()));
            let may = may_fail((), &e, &PbConsts::of(&c, &strength()), r_bound);
            if exact.broken.is_some() {
                assert!(may, "{k:?}");
                broken += 1;
            } else if !may {
                cleared += 1;
            }
        }
        assert!(broken > 1000 && cleared > 1000, "{broken} {cleared}");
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
