//! Rigid convex blocks: shape in the body frame and exact mass properties.

use crate::geometry::polyhedron::ConvexPolyhedron;
use crate::geometry::pose::principal_rotation;
use glam::{DMat3, DQuat, DVec3};

/// One rigid block. The body frame has its origin at the block centroid and its axes along the
/// block's principal axes of inertia, so the body inertia tensor is diagonal.
#[derive(Clone, Debug)]
pub struct Block {
    /// Shape in the body frame.
    pub shape: ConvexPolyhedron,
    /// Distinct vertices in the body frame (platen and AABB queries).
    pub verts: Vec<DVec3>,
    /// Volume (m³).
    pub volume_m3: f64,
    /// Mass (kg).
    pub mass_kg: f64,
    /// Principal moments of inertia (kg m^2) about the body axes.
    pub inertia_kg_m2: DVec3,
    /// Initial centroid (m) and orientation (body -> world).
    pub x0_m: DVec3,
    /// Initial orientation (body -> world).
    pub q0: DQuat,
    /// Radius of the ball about the centroid enclosing the block (m): a bound for contact
    /// search and time-step estimates.
    pub r_enclosing_m: f64,
    /// Radius of the block's minimum enclosing sphere (Welzl; m): PFC 7's rblock radius,
    /// used by the `pfc` and `pfc-area` sections and their contact stiffnesses.
    pub r_mes_m: f64,
    /// Volume-equivalent radius (m).
    pub r_eq_m: f64,
    /// Voronoi cell the block was cut from.
    pub cell: u32,
}

impl Block {
    /// Build a block of density `rho` from a polyhedron given in world coordinates.
    pub fn from_world(poly: &ConvexPolyhedron, rho: f64, cell: u32) -> Block {
        let mp = poly.mass_props();
        let (rot, _) = principal_rotation(mp.covariance_m5);
        // Right-handedness is guaranteed by principal_rotation, so rot is a proper rotation.
        let shape = poly.transformed(rot, -(rot * mp.centroid_m));
        let inertia_w = mp.inertia(rho);
        let ib = rot * inertia_w * rot.transpose();
        let q0 = DQuat::from_mat3(&rot.transpose()).normalize();
        let verts = shape.vertices();
        Block {
            r_enclosing_m: verts.iter().map(|v| v.length()).fold(0.0, f64::max),
            r_mes_m: crate::geometry::enclosing_ball::min_enclosing_ball(&verts).1,
            verts,
            shape,
            volume_m3: mp.volume_m3,
            mass_kg: rho * mp.volume_m3,
            inertia_kg_m2: DVec3::new(ib.x_axis.x, ib.y_axis.y, ib.z_axis.z),
            x0_m: mp.centroid_m,
            q0,
            r_eq_m: (3.0 * mp.volume_m3 / (4.0 * std::f64::consts::PI)).cbrt(),
            cell,
        }
    }

    /// The block's shape in world coordinates for pose `(x, q)`.
    pub fn world_shape(&self, x: DVec3, q: DQuat) -> ConvexPolyhedron {
        self.shape.transformed(DMat3::from_quat(q), x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::polyhedron::FaceTag;

    #[test]
    fn box_block_inertia_and_frame() {
        let rot = DMat3::from_axis_angle(DVec3::new(1.0, -2.0, 0.5).normalize(), 1.1);
        let b = ConvexPolyhedron::from_box(
            DVec3::new(-1.0, -0.5, -0.25),
            DVec3::new(1.0, 0.5, 0.25),
            FaceTag::Other,
        )
        .transformed(rot, DVec3::new(3.0, 1.0, 2.0));
        let blk = Block::from_world(&b, 2.0, 0);
        assert!((blk.volume_m3 - 1.0).abs() < 1e-12);
        assert!((blk.mass_kg - 2.0).abs() < 1e-12);
        // Box 2 x 1 x 0.5, m = 2: I = m (b^2 + c^2) / 12 sorted by the body axes (major first).
        let i = blk.inertia_kg_m2;
        assert!((i.x - 2.0 * (1.0 + 0.25) / 12.0).abs() < 1e-12, "{i:?}");
        assert!((i.y - 2.0 * (4.0 + 0.25) / 12.0).abs() < 1e-12);
        assert!((i.z - 2.0 * (4.0 + 1.0) / 12.0).abs() < 1e-12);
        // The world shape at the initial pose is the input.
        let w = blk.world_shape(blk.x0_m, blk.q0);
        let (lo, hi) = w.aabb();
        let (lo2, hi2) = b.aabb();
        assert!((lo - lo2).length() < 1e-12 && (hi - hi2).length() < 1e-12);
        assert!((blk.x0_m - DVec3::new(3.0, 1.0, 2.0)).length() < 1e-12);
    }
}
