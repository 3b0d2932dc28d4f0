pub mod calibrate;
pub mod common;
pub mod convergence;
pub mod convert;
pub mod crush;
pub mod demo;
pub mod fg_train;
pub mod info;
pub mod phantom;
pub mod score;
pub mod segment;
pub mod stitch;
pub mod study;

pub mod fit;
pub mod fractal;
pub mod measure;
pub mod weibull;
