//! Contact laws: pure functions from relative kinematics to force and moment.

pub(crate) mod lane;
pub mod linear;
pub mod parallel_bond;
