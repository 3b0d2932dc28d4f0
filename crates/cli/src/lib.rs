//! The `grainbreak` command line as a library: every subcommand's arguments (`cmd::<name>::Args`)
//! and the functions that turn them into library calls. The binary (`main.rs`) parses and
//! dispatches; the Python package (`crates/python`) parses its keyword arguments with the same
//! `Args`, so option names, defaults and checks have one definition.

pub mod cmd;
