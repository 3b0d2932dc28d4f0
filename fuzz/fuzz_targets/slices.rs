#![no_main]
//! Slice folders: the input is split at the first 0xFF 0x00 0xFF marker into two image files
//! (PNG or TIFF by the first byte) read as one stack.
use libfuzzer_sys::fuzz_target;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let cut = rest
        .windows(3)
        .position(|w| w == [0xff, 0x00, 0xff])
        .unwrap_or(rest.len());
    let (a, b) = (&rest[..cut], rest.get(cut + 3..).unwrap_or(&[]));
    let dir = common::scratch().join("slices");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ext = if mode & 1 == 0 { "png" } else { "tif" };
    std::fs::write(dir.join(format!("s_0001.{ext}")), a).unwrap();
    std::fs::write(dir.join(format!("s_0002.{ext}")), b).unwrap();
    let _ = grainbreak_volume::read_volume(&dir, &Default::default());
});
