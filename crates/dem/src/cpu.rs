//! The CPU tokens of `grainbreak_volume::cpu` (one detection for every crate): a function
//! that runs AVX2 code takes an [`Avx2`], which only [`Avx2::detect`] can make.

pub use grainbreak_volume::cpu::Avx2;
