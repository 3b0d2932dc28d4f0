//! Contact laws: pure functions from relative kinematics to force and moment.

pub mod linear;
pub mod parallel_bond;
