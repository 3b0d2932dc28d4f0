//! The Verlet list of unbonded block pairs: rebuilt by sweep and prune when some block has
//! travelled more than half the margin.

use super::*;

impl Crusher {
    /// World shape and world distinct vertices of block i.
    pub(super) fn world_shape_verts(&self, i: usize) -> (ConvexPolyhedron, Vec<DVec3>) {
        let b = &self.bodies[i];
        let r = DMat3::from_quat(b.q);
        let verts = self.model.blocks[i]
            .verts
            .iter()
            .map(|v| r * *v + b.x)
            .collect();
        (self.model.blocks[i].shape.transformed(r, b.x), verts)
    }

    /// Rebuild the Verlet list: sweep and prune on the world boxes, then drop pairs handled by
    /// a bond and pairs whose face-normal gap exceeds the margin. Shear histories carry over.
    pub(super) fn rebuild_near(&mut self) {
        let n = self.bodies.len();
        let shapes: Vec<(ConvexPolyhedron, Vec<DVec3>)> = (0..n)
            .into_par_iter()
            .map(|i| self.world_shape_verts(i))
            .collect();
        let (lo, hi): (Vec<DVec3>, Vec<DVec3>) = shapes
            .iter()
            .map(|s| {
                s.1.iter()
                    .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(l, h), v| {
                        (l.min(*v), h.max(*v))
                    })
            })
            .unzip();
        let cand = sweep_and_prune(&lo, &hi, self.margin_m);
        let margin = self.margin_m;
        let keep: Vec<(u32, u32)> = cand
            .par_iter()
            .filter(|&&(a, b)| !self.bond_pairs.contains(&(a, b)))
            .filter(|&&(a, b)| {
                let g = self.group_of[a as usize];
                g == u32::MAX || g != self.group_of[b as usize]
            })
            .filter(|&&(a, b)| {
                let (sa, sb) = (&shapes[a as usize], &shapes[b as usize]);
                sat_axis(&sa.0, &sa.1, &sb.0, &sb.1).0 <= margin
            })
            .copied()
            .collect();
        let old = std::mem::take(&mut self.near);
        let mut near = Vec::with_capacity(keep.len());
        for (a, b) in keep {
            let fs = old
                .binary_search_by(|q| (q.a, q.b).cmp(&(a, b)))
                .map(|k| old[k].fs)
                .unwrap_or(DVec3::ZERO);
            let (kn, ks) = linear_stiffness(
                &self.model.blocks[a as usize],
                &self.model.blocks[b as usize],
                &self.p,
            );
            near.push(NearPair {
                a,
                b,
                kn,
                ks,
                fs,
                wake_path: 0.0,
                geom: None,
                geom_path: 0.0,
            });
        }
        self.near = near;
        self.near_eval = vec![PairEval::default(); self.near.len()];
        self.verlet_x = self.bodies.iter().map(|b| b.x).collect();
        self.verlet_q = self.bodies.iter().map(|b| b.q).collect();
        self.verlet_path.clone_from(&self.path_m);
        self.counters.rebuilds += 1;
    }

    pub(super) fn verlet_stale(&self) -> bool {
        let half = 0.5 * self.margin_m;
        self.bodies.iter().enumerate().any(|(i, b)| {
            // The travel of the body's points since the rebuild is at most the growth of its
            // path (speeds times dt, summed): below that no rotation logarithm is needed (the
            // factor covers the rounding of both sums).
            if self.path_m[i] - self.verlet_path[i] <= 0.999 * half {
                return false;
            }
            let ang = rot_log(b.q * self.verlet_q[i].inverse()).length();
            (b.x - self.verlet_x[i]).length() + ang * self.model.blocks[i].r_enclosing_m > half
        })
    }
}
