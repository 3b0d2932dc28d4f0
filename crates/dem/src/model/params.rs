//! Parameters of a crush. Defaults are Table 1 of the paper; parameters the paper does not state
//! default to PFC3D's defaults (`shared/design/dem.md`), each documented where it is defined.

use crate::error::DemError;
use crate::geometry::cut::CutParams;
use serde::{Deserialize, Serialize};

/// Bond cross-section used by the linear parallel bond.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BondSection {
    /// The shared face itself: area, second moments and extreme fibres of the face polygon,
    /// bond length = distance between the block centroids along the normal (physical default,
    /// as in rigid-body-spring networks).
    Face,
    /// PFC 7's definition: a disc of radius `pb_rmul * min(R1, R2)`, `R_i` the radius of block
    /// i's minimum enclosing sphere; `A = pi R^2`, `I = pi R^4 / 4`, `J = 2 I`, bond length
    /// `R1 + R2`. Linear contacts and walls use the same `R_i`.
    Pfc,
    /// PFC's `contact-resolution update-area` reading: a disc with the shared face's area
    /// times `pb_rmul^2` (so `R_bar = pb_rmul sqrt(A_face / pi)`), otherwise as `Pfc`.
    #[serde(rename = "pfc-area")]
    PfcArea,
}

/// Every parameter of a crush (SI units). Serialises to/from TOML; unknown keys are an error.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    // --- block model ---
    /// Number of Voronoi seeds N_c (paper: 500, from its convergence study).
    pub n_blocks: usize,
    /// RNG seed of the seed placement.
    pub seed: u64,
    /// Lloyd (k-means) iterations of the seed placement.
    pub lloyd_iterations: usize,
    /// Surface cut options.
    pub cut: CutParams,
    /// Faces whose shared area is below this fraction of the mean bond area are not bonded
    /// (the "gap limitation": only face-to-face neighbours are bonded, never edge or vertex
    /// contacts), unless `bond_gap_ratio` is set.
    pub min_bond_area_ratio: f64,
    /// Bond every contact, not only shared faces (PFC's `bond gap` reading): when set, every
    /// pair of blocks whose gap is at most this fraction of the mean volume-equivalent block
    /// radius (plus 1e-9 of it for rounding; 0 = touching) is bonded: shared faces below
    /// `min_bond_area_ratio` and blocks that touch only along an edge or at a vertex
    /// (`model::bond::make_gap_bond`). Unset (the default): shared faces only. Range [0, 0.1].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bond_gap_ratio: Option<f64>,

    // --- Table 1 ---
    /// Particle density (kg/m^3). Table 1: 2650.
    pub density_kg_m3: f64,
    /// Local damping coefficient alpha. Table 1: 0.5.
    pub local_damping: f64,
    /// Friction coefficient of block-block and block-platen contacts. Table 1: 0.5.
    pub friction: f64,
    /// Bond effective modulus E_bar (Pa). Table 1: 1.9 GPa.
    pub bond_modulus_pa: f64,
    /// Bond normal-to-shear stiffness ratio kappa_bar. Table 1: 2.5.
    pub bond_stiffness_ratio: f64,
    /// Bond tensile strength sigma_c (Pa). Table 1: 29 MPa.
    pub bond_tensile_strength_pa: f64,
    /// Bond cohesion c (Pa). Table 1: 28.5 MPa.
    pub bond_cohesion_pa: f64,
    /// Bond friction angle phi (degrees). Not in the paper; PFC default 0.
    pub bond_friction_angle_deg: f64,
    /// Moment contribution factor beta in the bond stresses. Not in the paper; PFC default 1.
    pub moment_factor: f64,
    /// Bond radius multiplier lambda (pfc section only). Not in the paper; PFC default 1.
    pub bond_radius_multiplier: f64,
    /// Bond cross-section mode.
    pub bond_section: BondSection,
    /// Block (linear contact) effective modulus E* (Pa). Table 1: 1.9 GPa.
    pub block_modulus_pa: f64,
    /// Block normal-to-shear stiffness ratio kappa. Table 1: 2.5.
    pub block_stiffness_ratio: f64,
    /// Platen (wall) modulus E_w (Pa). Table 1: 1.9 GPa.
    pub wall_modulus_pa: f64,
    /// Platen normal-to-shear stiffness ratio. Table 1: 1.
    pub wall_stiffness_ratio: f64,

    // --- loading and run control ---
    /// Speed of EACH platen (m/s); the platens approach each other at twice this speed.
    /// Paper: 0.04 m/s.
    pub platen_velocity_m_s: f64,
    /// Duration of the smooth (half-cosine) velocity ramp from rest (s).
    pub ramp_time_s: f64,
    /// Time-step safety factor s: dt = s x the leapfrog stability limit 2 / omega_max of the
    /// bonded assembly with its platen contacts. Default 0.4, PFC's own automatic step (0.42
    /// of that limit on sand_finer.stl): at 0.8 two of eleven measured peaks were 3.5 % and
    /// 6.8 % off the value that 0.4, 0.2 and 0.1 agree on (bench/dem/README.md, dt ladder).
    pub timestep_safety: f64,
    /// Use this time step instead of the automatic one (must not exceed the critical one).
    pub dt_s: Option<f64>,
    /// Gravity along -z (m/s^2); off by default as in a platen test the weight is negligible.
    pub gravity_m_s2: f64,
    /// Stop once the platen force has fallen below this fraction of the peak after the peak.
    pub drop_fraction: f64,
    /// After the drop, keep loading for this further platen closure (fraction of the initial
    /// gap) so that fragments separate before they are counted.
    pub post_drop_closure_ratio: f64,
    /// Stop at this platen closure (fraction of the initial gap) in any case.
    pub max_closure_ratio: f64,
    /// Hard limit on the number of steps.
    pub max_steps: u64,
    /// Record a force-displacement row every this many steps. Output only: the peak and the
    /// failure rules are evaluated on every step.
    pub record_every: u64,
    /// Low-pass of the platen forces read by the peak, the failure rules and the rows: the
    /// time-weighted mean over this much platen closure (fraction of the initial gap;
    /// [0, 0.01]). The default, 1.5e-4, is ~50 steps at Table 1's speed on a 1.5 mm grain: it
    /// averages out contact rattling (periods ~1e-7 s) and is 1/500 of the closure to the
    /// peak.
    pub force_window_closure_ratio: f64,
    /// Write a ParaView frame every this many steps (0 = only before and after).
    pub vtk_every: u64,
    /// A fragment is primary when it holds at least this fraction of the grain volume.
    pub primary_fragment_ratio: f64,
    /// Failure is also declared, after the peak, once the largest bonded fragment holds less
    /// than this fraction of the grain volume (the grain has split, whatever the force does
    /// next); 0 disables the rule. Without it a grain that shatters in one burst but whose
    /// rubble keeps carrying load is compacted to `max_closure_ratio`, and the compaction
    /// force, not the splitting force, becomes the "peak".
    pub split_largest_ratio: f64,
    /// Bonds whose force is below this fraction of their strength-force are ignored in the
    /// "loose" fragment count (the strict count uses every intact bond).
    pub loose_bond_ratio: f64,
    /// Verlet-list margin of the contact search, as a fraction of the mean block radius.
    pub contact_margin_ratio: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            n_blocks: 500,
            seed: 1,
            lloyd_iterations: 8,
            cut: CutParams::default(),
            min_bond_area_ratio: 1e-3,
            bond_gap_ratio: None,
            density_kg_m3: 2650.0,
            local_damping: 0.5,
            friction: 0.5,
            bond_modulus_pa: 1.9e9,
            bond_stiffness_ratio: 2.5,
            bond_tensile_strength_pa: 29e6,
            bond_cohesion_pa: 28.5e6,
            bond_friction_angle_deg: 0.0,
            moment_factor: 1.0,
            bond_radius_multiplier: 1.0,
            bond_section: BondSection::Face,
            block_modulus_pa: 1.9e9,
            block_stiffness_ratio: 2.5,
            wall_modulus_pa: 1.9e9,
            wall_stiffness_ratio: 1.0,
            platen_velocity_m_s: 0.04,
            ramp_time_s: 2e-4,
            timestep_safety: 0.4,
            dt_s: None,
            gravity_m_s2: 0.0,
            drop_fraction: 0.3,
            post_drop_closure_ratio: 0.01,
            max_closure_ratio: 0.5,
            max_steps: 5_000_000,
            record_every: 50,
            force_window_closure_ratio: 1.5e-4,
            vtk_every: 0,
            primary_fragment_ratio: 0.05,
            split_largest_ratio: 0.7,
            loose_bond_ratio: 0.01,
            contact_margin_ratio: 0.05,
        }
    }
}

impl Params {
    /// Parse TOML (missing keys take their defaults) and validate.
    pub fn from_toml(text: &str) -> Result<Params, DemError> {
        let p: Params = toml::from_str(text).map_err(|e| DemError::Config(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// TOML text of these parameters.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Reject parameters outside their physical range with a message naming the parameter.
    pub fn validate(&self) -> Result<(), DemError> {
        if self.n_blocks < 10 || self.n_blocks > 100_000 {
            return Err(DemError::param(
                "n_blocks",
                format!("{} is outside 10..=100000", self.n_blocks),
            ));
        }
        // Every real parameter has a documented range (README of this crate): beyond it a
        // run is either meaningless (a 1e30 kg/m^3 grain) or never ends (a 1e-30 safety
        // factor), so it is refused before any work.
        let within = |name: &'static str, v: f64, lo: f64, hi: f64, lo_open: bool| {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                let l = if lo_open { "(" } else { "[" };
                Err(DemError::param(
                    name,
                    format!("{v} is outside {l}{lo:e}, {hi:e}]"),
                ))
            }
        };
        within("density_kg_m3", self.density_kg_m3, 100.0, 3e4, false)?;
        for (name, v) in [
            ("bond_modulus_pa", self.bond_modulus_pa),
            ("block_modulus_pa", self.block_modulus_pa),
            ("wall_modulus_pa", self.wall_modulus_pa),
        ] {
            within(name, v, 1e3, 1e13, false)?;
        }
        for (name, v) in [
            ("bond_tensile_strength_pa", self.bond_tensile_strength_pa),
            ("bond_cohesion_pa", self.bond_cohesion_pa),
        ] {
            within(name, v, 1.0, 1e11, false)?;
        }
        for (name, v) in [
            ("bond_stiffness_ratio", self.bond_stiffness_ratio),
            ("block_stiffness_ratio", self.block_stiffness_ratio),
            ("wall_stiffness_ratio", self.wall_stiffness_ratio),
        ] {
            within(name, v, 0.1, 100.0, false)?;
        }
        within(
            "bond_radius_multiplier",
            self.bond_radius_multiplier,
            0.0,
            2.0,
            true,
        )?;
        // Below 1 mm/s a crush to 40 % closure takes ~1e8 steps (hours): a slip of the unit,
        // not a study (the paper's range is 0.01-0.5 m/s).
        within(
            "platen_velocity_m_s",
            self.platen_velocity_m_s,
            1e-3,
            10.0,
            false,
        )?;
        within("timestep_safety", self.timestep_safety, 0.01, 1.0, false)?;
        within("max_closure_ratio", self.max_closure_ratio, 0.0, 0.95, true)?;
        within(
            "contact_margin_ratio",
            self.contact_margin_ratio,
            0.0,
            1.0,
            true,
        )?;
        within("friction", self.friction, 0.0, 10.0, false)?;
        within("moment_factor", self.moment_factor, 0.0, 1.0, false)?;
        within("ramp_time_s", self.ramp_time_s, 0.0, 0.01, false)?;
        within("gravity_m_s2", self.gravity_m_s2, 0.0, 100.0, false)?;
        within(
            "post_drop_closure_ratio",
            self.post_drop_closure_ratio,
            0.0,
            0.5,
            false,
        )?;
        within(
            "min_bond_area_ratio",
            self.min_bond_area_ratio,
            0.0,
            1.0,
            false,
        )?;
        within("loose_bond_ratio", self.loose_bond_ratio, 0.0, 1.0, false)?;
        if let Some(g) = self.bond_gap_ratio {
            within("bond_gap_ratio", g, 0.0, 0.1, false)?;
        }
        if self.lloyd_iterations > 1000 {
            return Err(DemError::param(
                "lloyd_iterations",
                format!("{} is outside 0..=1000", self.lloyd_iterations),
            ));
        }
        if self.max_steps > 1_000_000_000 {
            return Err(DemError::param(
                "max_steps",
                format!("{} is outside 1..=1000000000", self.max_steps),
            ));
        }
        if !(0.0..1.0).contains(&self.local_damping) {
            return Err(DemError::param(
                "local_damping",
                format!("{} is outside [0, 1)", self.local_damping),
            ));
        }
        if !(0.0..90.0).contains(&self.bond_friction_angle_deg) {
            return Err(DemError::param(
                "bond_friction_angle_deg",
                format!("{} is outside [0, 90)", self.bond_friction_angle_deg),
            ));
        }
        if !(0.0..=0.01).contains(&self.force_window_closure_ratio) {
            return Err(DemError::param(
                "force_window_closure_ratio",
                format!("{} is outside [0, 0.01]", self.force_window_closure_ratio),
            ));
        }
        if !(self.drop_fraction > 0.0 && self.drop_fraction < 1.0) {
            return Err(DemError::param(
                "drop_fraction",
                format!("{} is outside (0, 1)", self.drop_fraction),
            ));
        }
        if !(0.0..1.0).contains(&self.split_largest_ratio) {
            return Err(DemError::param(
                "split_largest_ratio",
                format!("{} is outside [0, 1)", self.split_largest_ratio),
            ));
        }
        if !(self.primary_fragment_ratio > 0.0 && self.primary_fragment_ratio < 1.0) {
            return Err(DemError::param(
                "primary_fragment_ratio",
                format!("{} is outside (0, 1)", self.primary_fragment_ratio),
            ));
        }
        if let Some(dt) = self.dt_s {
            within("dt_s", dt, 0.0, 1e-3, true)?;
        }
        if self.record_every == 0 {
            return Err(DemError::param("record_every", "must be at least 1"));
        }
        if self.max_steps == 0 {
            return Err(DemError::param("max_steps", "must be at least 1"));
        }
        if !(self.cut.merge_volume_ratio.is_finite()
            && (0.0..=2.0).contains(&self.cut.merge_volume_ratio))
        {
            return Err(DemError::param(
                "cut.merge_volume_ratio",
                format!("{} is outside [0, 2]", self.cut.merge_volume_ratio),
            ));
        }
        if self.cut.max_depth > 6 {
            return Err(DemError::param(
                "cut.max_depth",
                "at most 6 (64 pieces per cell)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_table_1_and_roundtrip_toml() {
        let p = Params::default();
        p.validate().unwrap();
        assert_eq!(p.density_kg_m3, 2650.0);
        assert_eq!(p.bond_tensile_strength_pa, 29e6);
        assert_eq!(p.bond_cohesion_pa, 28.5e6);
        assert_eq!(p.wall_stiffness_ratio, 1.0);
        let q = Params::from_toml(&p.to_toml()).unwrap();
        assert_eq!(q.to_toml(), p.to_toml());
        let r = Params::from_toml("n_blocks = 60\nbond_section = \"pfc\"\n").unwrap();
        assert_eq!(r.n_blocks, 60);
        assert_eq!(r.bond_section, BondSection::Pfc);
        let r = Params::from_toml("bond_section = \"pfc-area\"\n").unwrap();
        assert_eq!(r.bond_section, BondSection::PfcArea);
        assert!(Params::from_toml("bond_section = \"pfcarea\"\n").is_err());
        assert_eq!(r.friction, 0.5);
        // The edge/vertex bond option: off by default and absent from the default TOML (so
        // existing configurations and outputs are unchanged), on with a gap tolerance.
        assert_eq!(p.bond_gap_ratio, None);
        assert!(!p.to_toml().contains("bond_gap_ratio"));
        let g = Params::from_toml("bond_gap_ratio = 0.0\n").unwrap();
        assert_eq!(g.bond_gap_ratio, Some(0.0));
        assert_eq!(
            Params::from_toml(&g.to_toml()).unwrap().bond_gap_ratio,
            Some(0.0)
        );
    }

    #[test]
    fn absurd_parameters_are_rejected() {
        assert!(Params::from_toml("bond_modulus_pa = -1.0").is_err());
        assert!(Params::from_toml("n_blocks = 5").is_err());
        assert!(Params::from_toml("local_damping = 1.5").is_err());
        assert!(Params::from_toml("timestep_safety = 2.0").is_err());
        assert!(Params::from_toml("no_such_key = 1").is_err());
        assert!(Params::from_toml("bond_tensile_strength_pa = nan").is_err());
        // The reproducers of issue 16: each ran for minutes or gave a 0 N peak with exit 0.
        for (toml, key) in [
            ("density_kg_m3 = 1e30", "density_kg_m3"),
            ("platen_velocity_m_s = 1e30", "platen_velocity_m_s"),
            ("platen_velocity_m_s = 1e-30", "platen_velocity_m_s"),
            ("timestep_safety = 1e-30", "timestep_safety"),
            ("ramp_time_s = 1e30", "ramp_time_s"),
            ("lloyd_iterations = 4294967295", "lloyd_iterations"),
            ("max_steps = 18446744073709551615", "max_steps"),
            ("dt_s = 1.0", "dt_s"),
            ("bond_radius_multiplier = 0.0", "bond_radius_multiplier"),
            ("bond_gap_ratio = 0.5", "bond_gap_ratio"),
            ("bond_gap_ratio = -1e-3", "bond_gap_ratio"),
        ] {
            let e = Params::from_toml(toml).unwrap_err().to_string();
            assert!(e.contains(key), "{toml}: {e}");
        }
        // The edges of the ranges are valid.
        assert!(Params::from_toml("timestep_safety = 1.0\nplaten_velocity_m_s = 10.0").is_ok());
        assert!(Params::from_toml("density_kg_m3 = 100.0\nramp_time_s = 0.0").is_ok());
    }
}
