//! Equations of motion: leapfrog integration with quaternions, local damping, time step.

pub mod assembly_frequency;
pub mod damping;
pub mod integrate;
pub mod integrate_lanes;
pub mod timestep;
