//! Decoder-only timing on a random image embedding (no encoder): seconds per prompt of
//! `FastDecoder::decode` for a batch size, and optionally of candle-transformers' stock
//! `MaskDecoder` on the same embedding. Used while optimising the decoder; the side-by-side
//! figure that counts is `bench/sam/run.sh`.
//!
//! Usage: decoder_bench [--batch B] [--reps R] [--stock] [--encoder-first] [--candle-encoder]
//!   [--portable-kernels] [--profile]
//!
//! `--encoder-first` runs the image encoder once before (as AMG does; with
//! `--candle-encoder` candle's) to check its effect on the decoder; the last three flags set
//! the [`grainbreak_sam::SamOptions`] of the same names.

use candle_core::{Device, Tensor};
use grainbreak_sam::checkpoint::ModelSpec;
use grainbreak_sam::random::{random_state_dict, write_safetensors};
use grainbreak_sam::{DeviceChoice, SamModel, SamOptions};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| d.to_string())
    };
    let batch: usize = get("--batch", "16").parse()?;
    let reps: usize = get("--reps", "2").parse()?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("random.safetensors");
    write_safetensors(&path, &random_state_dict(&ModelSpec::mobile_sam(), 1)?)?;
    let mut model = SamModel::load(&path, DeviceChoice::Cpu)?;
    let flag = |k: &str| args.iter().any(|a| a == k);
    model.set_options(SamOptions {
        candle_encoder: flag("--candle-encoder"),
        portable_kernels: flag("--portable-kernels"),
        profile: flag("--profile"),
    });
    let emb = Tensor::randn(0f32, 1f32, (1, 256, 64, 64), &Device::Cpu)?;
    if args.iter().any(|a| a == "--encoder-first") {
        // Run the image encoder once first (as AMG does), to see its effect on the decoder.
        let rgb = vec![100u8; 1024 * 1024 * 3];
        model.embed_resized_rgb(&rgb, 1024, 1024)?;
    }
    let img = model.decoder.prepare(&emb)?;
    let pts: Vec<[f64; 2]> = (0..batch)
        .map(|i| [(37 * i % 1024) as f64, (91 * i % 1024) as f64])
        .collect();
    for r in 0..reps {
        let (t, c) = (Instant::now(), cpu_s());
        let (m, _) = model.decoder.decode(&img, &pts)?;
        let (s, cs) = (t.elapsed().as_secs_f64(), cpu_s() - c);
        println!(
            "rep {r}: batch {batch}: {s:.3} s wall, {:.4} s per prompt, {:.4} CPU-s per prompt",
            s / batch as f64,
            cs / batch as f64
        );
        if r == 0 {
            // The fused CPU path against the tensor path (the one the tests compare with
            // candle-transformers' decoder).
            let (t, _) = model
                .decoder
                .decode_with(&img, &pts, model.decoder.gelu, false)?;
            let d = (&m - &t)?.abs()?.max_all()?.to_scalar::<f32>()?;
            let sc = t.abs()?.max_all()?.to_scalar::<f32>()?;
            println!("  max |fused - tensor path| = {d:.3e} (max |mask| {sc:.3e})");
        }
    }
    Ok(())
}

/// User + system CPU seconds of this process (Linux `/proc/self/stat`, clock ticks of 1/100 s);
/// 0 elsewhere.
fn cpu_s() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = s
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}
