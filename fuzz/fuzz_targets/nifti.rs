#![no_main]
//! NIfTI-1/2, uncompressed and gzip: the first byte picks which (the gzip form is the same
//! bytes compressed, so the fuzzer's mutations reach the header through both paths).
use libfuzzer_sys::fuzz_target;
use std::io::Write;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let p = match mode % 3 {
        0 => common::file("f.nii", rest),
        1 => {
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(rest).unwrap();
            common::file("f.nii.gz", &e.finish().unwrap())
        }
        // Raw bytes named .nii.gz: corrupt or non-gzip streams.
        _ => common::file("g.nii.gz", rest),
    };
    let _ = grainbreak_volume::read_volume(&p, &Default::default());
});
