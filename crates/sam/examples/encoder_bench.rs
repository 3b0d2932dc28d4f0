//! Side-by-side timing of the image encoder on one 1024 x 1024 image: grainbreak's CPU
//! encoder (`SamModel::embed_resized_rgb`: TinyViT for MobileSAM, the ViT with its own
//! attention core for ViT-B) against candle-transformers' (`Sam::embeddings`), same random
//! weights, same image, one process. Prints both times, the ratio, and the largest
//! difference of the embeddings.
//!
//! Usage: encoder_bench [--variant mobile|vit-b] [--reps N] [--skip-stock]   (grainbreak's
//! encoder is timed N times, best and mean; `--skip-stock` leaves candle's out, for profiling)

use grainbreak_sam::checkpoint::ModelSpec;
use grainbreak_sam::random::{random_state_dict, write_safetensors};
use grainbreak_sam::{DeviceChoice, SamModel};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let reps: usize = args
        .iter()
        .position(|a| a == "--reps")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(3);
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("random.safetensors");
    let variant = args
        .iter()
        .position(|a| a == "--variant")
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
        .unwrap_or("mobile");
    let spec = match variant {
        "mobile" => ModelSpec::mobile_sam(),
        "vit-b" => ModelSpec::vit_b(),
        v => return Err(format!("--variant {v}: use mobile or vit-b").into()),
    };
    write_safetensors(&path, &random_state_dict(&spec, 1)?)?;
    let model = SamModel::load(&path, DeviceChoice::Cpu)?;
    let size = 1024;
    let rgb: Vec<u8> = (0..size * size)
        .flat_map(|i| {
            let (y, x) = (i / size, i % size);
            let v = (((x as f64 / 37.0).sin() + (y as f64 / 23.0).cos()) * 60.0 + 128.0) as u8;
            [v, v, v]
        })
        .collect();
    println!(
        "{} encoder, random weights, {size}x{size}, {} threads",
        spec.name(),
        rayon::current_num_threads()
    );
    let mut times = Vec::new();
    let mut ours = None;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        ours = Some(model.embed_resized_rgb(&rgb, size, size)?);
        times.push(t.elapsed().as_secs_f64());
    }
    let best = times.iter().cloned().fold(f64::INFINITY, f64::min);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    println!("grainbreak: best {best:.3} s, mean {mean:.3} s over {reps} runs");
    if args.iter().any(|a| a == "--skip-stock") {
        return Ok(());
    }
    let t = Instant::now();
    let theirs = model.embed_resized_rgb_candle(&rgb, size, size)?;
    let stock = t.elapsed().as_secs_f64();
    println!("candle-transformers: {stock:.3} s");
    println!(
        "ratio (candle-transformers / grainbreak): {:.2}x (best), {:.2}x (mean)",
        stock / best,
        stock / mean
    );
    let ours = ours.expect("at least one run");
    let d = (&ours - &theirs)?
        .abs()?
        .flatten_all()?
        .max(0)?
        .to_scalar::<f32>()?;
    let s = theirs.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?;
    println!(
        "max |difference| {d:e} (max |embedding| {s:.3}, relative {:e})",
        d / s
    );
    Ok(())
}
