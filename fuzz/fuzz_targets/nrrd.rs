#![no_main]
//! NRRD files (attached header; raw, gzip, ascii encodings) through the public reader.
use libfuzzer_sys::fuzz_target;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let p = common::file("f.nrrd", data);
    let _ = grainbreak_volume::read_volume(&p, &Default::default());
});
