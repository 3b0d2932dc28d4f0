//! Grain geometry: pose, seeds, Voronoi cells, surface cut and convex polyhedra.

pub mod cut;
pub mod enclosing_ball;
pub mod gap;
pub mod inside;
pub mod polyhedron;
pub mod pose;
pub mod seeds;
pub mod voronoi;
