//! Contact detection for unbonded pairs: broad phase and narrow phase.

pub mod broad;
pub mod narrow;
