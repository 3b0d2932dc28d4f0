//! Bonds on shared faces: face geometry, the bond frame glued to both blocks, stiffness.

use crate::geometry::polyhedron::{plane_basis, polygon_area_centroid, polygon_second_moments};
use crate::law::parallel_bond::{disc_section, BondSection, BondStrength, Fibres};
use crate::model::block::Block;
use crate::model::params::{BondSection as SectionMode, Params};
use glam::{DMat3, DQuat, DVec3};

/// A bond between blocks `a < b` (or any order; n points from a to b).
#[derive(Clone, Debug)]
pub struct Bond {
    pub a: u32,
    pub b: u32,
    /// Index of the face of each block that carries the bond (in `Block::shape.faces`).
    pub face_a: u32,
    pub face_b: u32,
    /// Bond frame in A's body frame: normal (A -> B) and principal in-plane axes.
    pub n_a: DVec3,
    pub e1_a: DVec3,
    pub e2_a: DVec3,
    /// Bond centroid relative to each block's centroid, in each block's body frame.
    pub p_a: DVec3,
    pub p_b: DVec3,
    /// Relative orientation `q_a^-1 q_b` when the bond was made.
    pub q_rel0: DQuat,
    pub section: BondSection,
    pub strength: BondStrength,
    /// Linear (frictional) part stiffness, N/m.
    pub kn_lin: f64,
    pub ks_lin: f64,
    /// Shared face polygon at bonding time (world) and its area/centroid/normal.
    pub face_world: Vec<DVec3>,
    pub face_area_m2: f64,
    pub centroid0_m: DVec3,
    pub normal0: DVec3,
    /// Bond length used for kn_bar = E_bar / L (m).
    pub length_m: f64,
    /// A rigid link: the two blocks were merged into one rigid body (a small piece glued to
    /// its neighbour, see `model::merge_small_blocks`). It is never evaluated and never
    /// breaks; it keeps the two blocks in the same fragment.
    pub rigid: bool,
}

/// PFC linear-contact stiffness between two blocks: kn = pi E* r^2 / (R1 + R2), r = min(R1, R2),
/// with R the volume-equivalent radius (the paper does not say which block radius PFC uses;
/// the equivalent radius is the natural size of a polyhedron), ks = kn / kappa.
pub fn linear_stiffness(a: &Block, b: &Block, p: &Params) -> (f64, f64) {
    let r = a.r_eq_m.min(b.r_eq_m);
    let kn = std::f64::consts::PI * p.block_modulus_pa * r * r / (a.r_eq_m + b.r_eq_m);
    (kn, kn / p.block_stiffness_ratio)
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
    let ra = DMat3::from_quat(a.q0);
    let rb = DMat3::from_quat(b.q0);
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
        SectionMode::Pfc => {
            let l = a.r_enclosing_m + b.r_enclosing_m;
            let r = p.bond_radius_multiplier * a.r_enclosing_m.min(b.r_enclosing_m);
            let kn = p.bond_modulus_pa / l;
            (disc_section(r, kn, kn / p.bond_stiffness_ratio), l)
        }
    };
    let (kn_lin, ks_lin) = linear_stiffness(a, b, p);
    Some(Bond {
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
    })
}
