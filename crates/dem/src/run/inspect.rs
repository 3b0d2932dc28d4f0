//! Reading the crusher's state: intact-bond graphs, ParaView frames, poses.

use super::*;

impl Crusher {
    /// Intact bonds as block pairs; with `loose`, the edges of
    /// [`crate::fragments::loose_edges`]: intact bonds that carry less than `loose_bond_ratio`
    /// of their strengths at the last step *and* join two blocks on a fracture surface are
    /// left out (halves that only hang together by unloaded bridges after the split count as
    /// separate, while a fragment at rest stays whole).
    pub fn intact_edges(&self, loose: bool) -> Vec<(usize, usize)> {
        let edges: Vec<(usize, usize)> = self
            .model
            .bonds
            .iter()
            .map(|b| (b.a as usize, b.b as usize))
            .collect();
        let intact: Vec<bool> = self.bond_state.iter().map(|s| s.intact).collect();
        if !loose {
            return edges
                .into_iter()
                .zip(&intact)
                .filter(|(_, &i)| i)
                .map(|(e, _)| e)
                .collect();
        }
        let r = self.p.loose_bond_ratio;
        // Stresses in the final poses.
        let rot: Vec<DMat3> = self.bodies.iter().map(|b| DMat3::from_quat(b.q)).collect();
        let loaded: Vec<bool> = (0..self.model.bonds.len())
            .map(|k| {
                let b = &self.model.bonds[k];
                if !intact[k] || b.rigid {
                    return false;
                }
                let (ia, ib) = (b.a as usize, b.b as usize);
                let [sigma, tau] = self.bond_table.stress(
                    k,
                    &self.bodies[ia],
                    &self.bodies[ib],
                    &rot[ia],
                    &rot[ib],
                );
                sigma.abs() >= r * b.strength.tensile_pa || tau >= r * b.strength.cohesion_pa
            })
            .collect();
        let rigid: Vec<bool> = self.model.bonds.iter().map(|b| b.rigid).collect();
        crate::fragments::loose_edges(self.bodies.len(), &edges, &intact, &loaded, &rigid)
    }

    /// Run the scalar reference paths of the bond and integration kernels instead of their
    /// AVX2 lanes (`on = false`), or the lanes where the CPU has AVX2 (`on = true`, the
    /// default). The results are the same bit for bit either way; this exists to check that.
    pub fn use_vector_kernels(&mut self, on: bool) {
        self.avx2 = crate::cpu::Avx2::detect().filter(|_| on);
    }

    /// The state at this step as a ParaView frame (poses, fragments, bond states and
    /// stresses, platens).
    pub fn frame_now(&self) -> Frame {
        let (pos, rot) = self.poses();
        let fragment = crate::fragments::components(self.bodies.len(), self.intact_edges(false))
            .into_iter()
            .map(|l| l as u32)
            .collect();
        let mut bond_state = vec![0u8; self.model.bonds.len()];
        for e in &self.recorder.breaks {
            bond_state[e.bond] = match e.mode {
                BreakMode::Tension => 1,
                BreakMode::Shear => 2,
            };
        }
        let rm: Vec<DMat3> = rot.iter().map(|q| DMat3::from_quat(*q)).collect();
        let (mut sigma, mut tau) = (vec![0.0; bond_state.len()], vec![0.0; bond_state.len()]);
        for (k, b) in self.model.bonds.iter().enumerate() {
            if self.bond_state[k].intact && !b.rigid {
                let (ia, ib) = (b.a as usize, b.b as usize);
                [sigma[k], tau[k]] =
                    self.bond_table
                        .stress(k, &self.bodies[ia], &self.bodies[ib], &rm[ia], &rm[ib]);
            }
        }
        Frame {
            step: self.step_count,
            time_s: self.time_s,
            pos,
            rot,
            fragment,
            bond_state,
            bond_sigma_pa: sigma,
            bond_tau_pa: tau,
            z_top_m: self.z_top_m,
            z_bot_m: self.z_bot_m,
            force_top_n: self.monitor.avg_top_n,
            force_bottom_n: self.monitor.avg_bot_n,
        }
    }

    /// Intact bonds as `(block a, block b, bond index)`.
    pub fn intact_bond_indices(&self) -> Vec<(usize, usize, usize)> {
        self.model
            .bonds
            .iter()
            .zip(&self.bond_state)
            .enumerate()
            .filter(|(_, (_, s))| s.intact)
            .map(|(k, (b, _))| (b.a as usize, b.b as usize, k))
            .collect()
    }

    /// Current block positions and orientations.
    pub fn poses(&self) -> (Vec<DVec3>, Vec<DQuat>) {
        (
            self.bodies.iter().map(|b| b.x).collect(),
            self.bodies.iter().map(|b| b.q).collect(),
        )
    }

    /// Number of unbonded contact pairs in the Verlet list.
    pub fn n_near_pairs(&self) -> usize {
        self.near.len()
    }
}
