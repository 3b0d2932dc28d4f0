#![no_main]
//! SAM checkpoints (PyTorch zip/pickle and safetensors): the first byte picks the extension.
use libfuzzer_sys::fuzz_target;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let ext = if mode & 1 == 0 { "pth" } else { "safetensors" };
    let p = common::file(&format!("f.{ext}"), rest);
    let _ = grainbreak_sam::checkpoint::Checkpoint::open(&p);
});
