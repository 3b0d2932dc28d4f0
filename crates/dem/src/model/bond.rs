//! Bonds on shared faces: face geometry, the bond frame glued to both blocks, stiffness.

use crate::geometry::polyhedron::{plane_basis, polygon_area_centroid, polygon_second_moments};
use crate::law::parallel_bond::{disc_section, BondSection, BondStrength, Fibres};
use crate::model::block::Block;
use crate::model::params::{BondSection as SectionMode, Params};
use glam::{DMat3, DQuat, DVec3};

/// A bond between blocks `a < b` (or any order; n points from a to b).
#[derive(Clone, Debug)]
pub struct Bond {
    /// First block.
    pub a: u32,
    /// Second block.
    pub b: u32,
    /// Index of the face of each block that carries the bond (in `Block::shape.faces`);
    /// `u32::MAX` for a bond on an edge or vertex contact ([`make_gap_bond`]).
    pub face_a: u32,
    /// Face of block B that carries the bond (`u32::MAX` off a face).
    pub face_b: u32,
    /// Bond frame in A's body frame: normal (A -> B) and principal in-plane axes.
    pub n_a: DVec3,
    /// First principal in-plane axis, in A's body frame.
    pub e1_a: DVec3,
    /// Second principal in-plane axis, in A's body frame.
    pub e2_a: DVec3,
    /// Bond centroid relative to each block's centroid, in each block's body frame.
    pub p_a: DVec3,
    /// Bond centroid relative to B's centroid, in B's body frame.
    pub p_b: DVec3,
    /// Relative orientation `q_a^-1 q_b` when the bond was made.
    pub q_rel0: DQuat,
    /// Section and stiffness of the parallel bond.
    pub section: BondSection,
    /// Strengths of the parallel bond.
    pub strength: BondStrength,
    /// Linear (frictional) part stiffness, N/m.
    pub kn_lin: f64,
    /// Linear (frictional) part shear stiffness, N/m.
    pub ks_lin: f64,
    /// Shared face polygon at bonding time (world) and its area/centroid/normal; for an edge or
    /// vertex contact the points of the touching feature, area 0, its midpoint and the
    /// centroid-to-centroid direction.
    pub face_world: Vec<DVec3>,
    /// Area of the shared face at bonding time (m²; 0 off a face).
    pub face_area_m2: f64,
    /// Centroid of the shared face at bonding time (world, m).
    pub centroid0_m: DVec3,
    /// Normal of the shared face at bonding time (world, A -> B).
    pub normal0: DVec3,
    /// Bond length used for kn_bar = E_bar / L (m).
    pub length_m: f64,
    /// A rigid link: the two blocks were merged into one rigid body (a small piece glued to
    /// its neighbour, see `model::merge_small_blocks`). It is never evaluated and never
    /// breaks; it keeps the two blocks in the same fragment.
    pub rigid: bool,
}

/// The block radius the contact models see: PFC 7 hands them the rblock's minimum enclosing
/// sphere (`pfc`, `pfc-area`); the `face` mode keeps the volume-equivalent radius, the natural
/// size of a polyhedron (a sliver's enclosing sphere is much larger than the sliver).
pub fn contact_radius(b: &Block, p: &Params) -> f64 {
    match p.bond_section {
        SectionMode::Face => b.r_eq_m,
        SectionMode::Pfc | SectionMode::PfcArea => b.r_mes_m,
    }
}

/// PFC linear-contact stiffness between two blocks (deformability method): kn = A E* / L with
/// A = pi min(R1, R2)^2 and L = R1 + R2, R from [`contact_radius`]; ks = kn / kappa.
pub fn linear_stiffness(a: &Block, b: &Block, p: &Params) -> (f64, f64) {
    let (ra, rb) = (contact_radius(a, p), contact_radius(b, p));
    let r = ra.min(rb);
    let kn = std::f64::consts::PI * p.block_modulus_pa * r * r / (ra + rb);
    (kn, kn / p.block_stiffness_ratio)
}

/// PFC wall (platen) stiffness of a block: kn = A E_w / L with A = pi R^2 and L = R, i.e.
/// pi E_w R, R from [`contact_radius`].
pub fn wall_stiffness(b: &Block, p: &Params) -> f64 {
    std::f64::consts::PI * p.wall_modulus_pa * contact_radius(b, p)
}

/// Make the bond for the shared face `poly` (world coordinates, CCW around the normal from
/// block `a` towards block `b`). Returns `None` for a degenerate face.
pub fn make_bond(
    ia: u32,
    ib: u32,
    faces: (u32, u32),
    a: &Block,
    b: &Block,
    poly: &[DVec3],
    p: &Params,
) -> Option<Bond> {
    let (area, c) = polygon_area_centroid(poly);
    if !(area > 0.0) {
        return None;
    }
    let n = crate::geometry::polyhedron::polygon_area_vector(poly).normalize();
    let (u, v) = plane_basis(n);
    let (iuu, ivv, iuv) = polygon_second_moments(poly, c, u, v);
    // Principal in-plane axes of the 2x2 second-moment tensor.
    let ang = 0.5 * (2.0 * iuv).atan2(iuu - ivv);
    let (e1, e2) = {
        let e1 = u * ang.cos() + v * ang.sin();
        (e1, n.cross(e1))
    };
    let (cs, sn) = (ang.cos(), ang.sin());
    let i1 = iuu * cs * cs + ivv * sn * sn + 2.0 * iuv * sn * cs;
    let i2 = iuu * sn * sn + ivv * cs * cs - 2.0 * iuv * sn * cs;
    let (section, length) = match p.bond_section {
        SectionMode::Face => {
            let l = (b.x0_m - a.x0_m).dot(n).abs();
            if !(l > 0.0 && i1 > 0.0 && i2 > 0.0) {
                return None;
            }
            let kn = p.bond_modulus_pa / l;
            let pts: Vec<[f64; 2]> = poly
                .iter()
                .map(|q| [(*q - c).dot(e1), (*q - c).dot(e2)])
                .collect();
            let r_max = poly.iter().map(|q| (*q - c).length()).fold(0.0, f64::max);
            (
                BondSection {
                    area_m2: area,
                    i1_m4: i1,
                    i2_m4: i2,
                    j_m4: i1 + i2,
                    fibres: Fibres::Polygon {
                        pts,
                        r_max_m: r_max,
                    },
                    kn_pa_m: kn,
                    ks_pa_m: kn / p.bond_stiffness_ratio,
                },
                l,
            )
        }
        SectionMode::Pfc | SectionMode::PfcArea => {
            let l = a.r_mes_m + b.r_mes_m;
            let r = if p.bond_section == SectionMode::Pfc {
                p.bond_radius_multiplier * a.r_mes_m.min(b.r_mes_m)
            } else {
                p.bond_radius_multiplier * (area / std::f64::consts::PI).sqrt()
            };
            let kn = p.bond_modulus_pa / l;
            (disc_section(r, kn, kn / p.bond_stiffness_ratio), l)
        }
    };
    Some(glued_bond(
        (ia, ib),
        faces,
        (a, b),
        (n, e1, e2),
        c,
        section,
        length,
        (poly, area),
        p,
    ))
}

/// Make the bond for blocks `a`, `b` that touch only along an edge or at a vertex (or within
/// `Params::bond_gap_ratio` of it): `feature` are the points of the touching feature, `point`
/// its midpoint (`geometry::gap::Touch`). The bond normal is the centroid-to-centroid direction
/// (a to b), the bond point the midpoint. Such a contact has no shared area, so only the `pfc`
/// section (a disc of `pb_rmul min(R1, R2)` whatever the contact) makes a bond; `face` and
/// `pfc-area`, whose sections are the shared area, return `None`. See the crate README.
pub fn make_gap_bond(
    ia: u32,
    ib: u32,
    a: &Block,
    b: &Block,
    point: DVec3,
    feature: &[DVec3],
    p: &Params,
) -> Option<Bond> {
    if p.bond_section != SectionMode::Pfc {
        return None;
    }
    let d = b.x0_m - a.x0_m;
    if !(d.length() > 0.0) {
        return None;
    }
    let n = d.normalize();
    let (e1, e2) = plane_basis(n);
    let l = a.r_mes_m + b.r_mes_m;
    let r = p.bond_radius_multiplier * a.r_mes_m.min(b.r_mes_m);
    let kn = p.bond_modulus_pa / l;
    let section = disc_section(r, kn, kn / p.bond_stiffness_ratio);
    Some(glued_bond(
        (ia, ib),
        (u32::MAX, u32::MAX),
        (a, b),
        (n, e1, e2),
        point,
        section,
        l,
        (feature, 0.0),
        p,
    ))
}

/// The bond with frame `(n, e1, e2)` (world) at `c`, glued to both blocks in their initial
/// poses.
#[allow(clippy::too_many_arguments)]
fn glued_bond(
    (ia, ib): (u32, u32),
    faces: (u32, u32),
    (a, b): (&Block, &Block),
    (n, e1, e2): (DVec3, DVec3, DVec3),
    c: DVec3,
    section: BondSection,
    length: f64,
    (poly, area): (&[DVec3], f64),
    p: &Params,
) -> Bond {
    let ra = DMat3::from_quat(a.q0);
    let rb = DMat3::from_quat(b.q0);
    let (kn_lin, ks_lin) = linear_stiffness(a, b, p);
    Bond {
        a: ia,
        b: ib,
        face_a: faces.0,
        face_b: faces.1,
        n_a: ra.transpose() * n,
        e1_a: ra.transpose() * e1,
        e2_a: ra.transpose() * e2,
        p_a: ra.transpose() * (c - a.x0_m),
        p_b: rb.transpose() * (c - b.x0_m),
        q_rel0: (a.q0.inverse() * b.q0).normalize(),
        section,
        strength: BondStrength {
            tensile_pa: p.bond_tensile_strength_pa,
            cohesion_pa: p.bond_cohesion_pa,
            tan_phi: p.bond_friction_angle_deg.to_radians().tan(),
            beta: p.moment_factor,
        },
        kn_lin,
        ks_lin,
        face_world: poly.to_vec(),
        face_area_m2: area,
        centroid0_m: c,
        normal0: n,
        length_m: length,
        rigid: false,
    }
}

#[cfg(test)]
mod tests {
    //! PFC 7 definitions on hand-built pairs, against the formulas written out here (PFC 7
    //! manual: linearpbond contact model, deformability method; rblock contact resolution).
    use super::*;
    use crate::geometry::polyhedron::{ConvexPolyhedron, FaceTag};
    use std::f64::consts::PI;

    /// Two unit cubes sharing the face x = 1, and that face CCW around +x (from a to b).
    fn cubes() -> (Block, Block, u32, u32, Vec<DVec3>) {
        let tag = FaceTag::Bisector { lo: 0, hi: 1 };
        let bar =
            ConvexPolyhedron::from_box(DVec3::ZERO, DVec3::new(2.0, 1.0, 1.0), FaceTag::Other);
        let left = bar.clip(DVec3::X, 1.0, tag, 1e-12).unwrap();
        let right = bar.clip(-DVec3::X, -1.0, tag, 1e-12).unwrap();
        let fa = left.faces.iter().position(|f| f.tag == tag).unwrap() as u32;
        let fb = right.faces.iter().position(|f| f.tag == tag).unwrap() as u32;
        let poly = vec![
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, 0.0, 1.0),
        ];
        (
            Block::from_world(&left, 2650.0, 0),
            Block::from_world(&right, 2650.0, 1),
            fa,
            fb,
            poly,
        )
    }

    fn params(section: SectionMode) -> Params {
        Params {
            bond_section: section,
            bond_radius_multiplier: 0.75,
            moment_factor: 0.5,
            bond_friction_angle_deg: 20.0,
            ..Params::default()
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs()
    }

    #[test]
    fn pfc_section_and_stiffnesses_of_two_unit_cubes() {
        let (a, b, fa, fb, poly) = cubes();
        let p = params(SectionMode::Pfc);
        // The rblock radius of a unit cube: its minimum enclosing sphere, sqrt(3) / 2.
        let r = 3f64.sqrt() / 2.0;
        assert!(close(a.r_mes_m, r) && close(b.r_mes_m, r));
        let bd = make_bond(0, 1, (fa, fb), &a, &b, &poly, &p).unwrap();
        let rb = 0.75 * r; // R_bar = pb_rmul min(R1, R2)
        let s = &bd.section;
        assert!(close(s.area_m2, PI * rb * rb));
        assert!(close(s.i1_m4, PI * rb.powi(4) / 4.0) && close(s.i2_m4, s.i1_m4));
        assert!(close(s.j_m4, PI * rb.powi(4) / 2.0));
        assert!(matches!(s.fibres, Fibres::Disc { radius_m } if close(radius_m, rb)));
        // pb_kn = E_bar / (R1 + R2), pb_ks = pb_kn / kratio.
        assert!(close(s.kn_pa_m, p.bond_modulus_pa / (2.0 * r)));
        assert!(close(s.ks_pa_m, s.kn_pa_m / p.bond_stiffness_ratio));
        assert!(close(bd.length_m, 2.0 * r));
        // Linear contact: kn = pi E* min(R1, R2)^2 / (R1 + R2); wall: kn = pi E R.
        assert!(close(
            bd.kn_lin,
            PI * p.block_modulus_pa * r * r / (2.0 * r)
        ));
        assert!(close(bd.ks_lin, bd.kn_lin / p.block_stiffness_ratio));
        assert!(close(wall_stiffness(&a, &p), PI * p.wall_modulus_pa * r));
        // Strength limits: pb_ten, pb_coh, pb_fa as tan, pb_mcf as beta.
        assert_eq!(bd.strength.tensile_pa, p.bond_tensile_strength_pa);
        assert_eq!(bd.strength.cohesion_pa, p.bond_cohesion_pa);
        assert!(close(bd.strength.tan_phi, 20f64.to_radians().tan()));
        assert_eq!(bd.strength.beta, 0.5);
    }

    #[test]
    fn pfc_area_section_is_a_disc_of_the_face_area() {
        let (a, b, fa, fb, poly) = cubes();
        let p = params(SectionMode::PfcArea);
        let r = 3f64.sqrt() / 2.0;
        let bd = make_bond(0, 1, (fa, fb), &a, &b, &poly, &p).unwrap();
        // Face area 1: R_bar = pb_rmul sqrt(1 / pi), A = pb_rmul^2.
        let rb = 0.75 / PI.sqrt();
        assert!(close(bd.section.area_m2, 0.75 * 0.75));
        assert!(close(bd.section.i1_m4, PI * rb.powi(4) / 4.0));
        assert!(close(bd.section.kn_pa_m, p.bond_modulus_pa / (2.0 * r)));
        assert!(close(bd.kn_lin, PI * p.block_modulus_pa * r / 2.0));
    }

    #[test]
    fn face_section_keeps_the_polygon_and_equivalent_radii() {
        let (a, b, fa, fb, poly) = cubes();
        let p = params(SectionMode::Face);
        let bd = make_bond(0, 1, (fa, fb), &a, &b, &poly, &p).unwrap();
        // The unit square: A = 1, I = 1/12 about both principal axes, J = 1/6, L = 1 (the
        // centroids are one apart along the normal).
        assert!(close(bd.section.area_m2, 1.0));
        assert!(close(bd.section.i1_m4, 1.0 / 12.0) && close(bd.section.i2_m4, 1.0 / 12.0));
        assert!(close(bd.section.j_m4, 1.0 / 6.0));
        assert!(close(bd.section.kn_pa_m, p.bond_modulus_pa));
        let req = (3.0 / (4.0 * PI)).cbrt();
        assert!(close(bd.kn_lin, PI * p.block_modulus_pa * req / 2.0));
        assert!(close(wall_stiffness(&a, &p), PI * p.wall_modulus_pa * req));
    }
}
