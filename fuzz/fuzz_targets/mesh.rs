#![no_main]
//! STL (ASCII, binary), PLY (ASCII, binary) and OBJ: the first byte picks the extension; a
//! mesh that reads must also survive the closed-mesh repair and the shape measures.
use libfuzzer_sys::fuzz_target;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let ext = ["stl", "ply", "obj", "mesh"][(mode % 4) as usize];
    let p = common::file(&format!("f.{ext}"), rest);
    if grainbreak_morph::read_mesh(&p).is_ok() {
        if let Ok(m) = grainbreak_morph::read_closed_mesh(&p) {
            let v = m.signed_volume();
            assert!(!v.is_nan(), "closed mesh with NaN volume");
        }
    }
});
