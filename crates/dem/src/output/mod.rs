//! Output files of a crush.
