#![no_main]
//! TIFF stacks (single and multi-page, ImageJ metadata) from bytes.
use libfuzzer_sys::fuzz_target;

fuzz_target!(init: {
    grainbreak_volume::budget::set_memory_limit(256 << 20);
}, |data: &[u8]| {
    let _ = grainbreak_volume::io::read_tiff_bytes(data.to_vec());
});
