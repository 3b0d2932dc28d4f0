//! Side-by-side timing of automatic mask generation on one slice: candle-transformers' own
//! `Sam::generate_masks` against grainbreak's AMG (`generate_masks` through
//! `CandlePredictor`), same random weights, same image, same point grid, both including the
//! image encoder. Prints both times and the ratio. Run through `bench/sam/run.sh`.
//!
//! Usage: amg_bench [--variant mobile|vit-b] [--points-per-side N] [--size PIXELS]
//!                  [--decode-batch B] [--skip-stock]

use candle_core::{Device, Tensor};
use grainbreak_sam::checkpoint::ModelSpec;
use grainbreak_sam::random::{random_state_dict, write_safetensors};
use grainbreak_sam::{CandlePredictor, DeviceChoice, SamModel};
use grainbreak_segment::stitch::amg::generator::{generate_masks, AmgOptions};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| d.to_string())
    };
    let variant = get("--variant", "mobile");
    let n: usize = get("--points-per-side", "8").parse()?;
    let size: usize = get("--size", "1024").parse()?;
    let batch: usize = get("--decode-batch", "16").parse()?;
    let skip_stock = args.iter().any(|a| a == "--skip-stock");
    let spec = match variant.as_str() {
        "mobile" => ModelSpec::mobile_sam(),
        "vit-b" => ModelSpec::vit_b(),
        v => return Err(format!("--variant {v}: use mobile or vit-b").into()),
    };
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("random.safetensors");
    write_safetensors(&path, &random_state_dict(&spec, 1)?)?;
    let model = SamModel::load(&path, DeviceChoice::Cpu)?;
    println!(
        "model {} ({} parameters, random weights), image {size}x{size}, {n}x{n} points, {} threads",
        model.spec.name(),
        model.n_params,
        rayon::current_num_threads()
    );
    // A grey image with some structure: discs on a gradient.
    let mut g = vec![0u8; size * size];
    for y in 0..size {
        for x in 0..size {
            let (fy, fx) = (y as f64 / size as f64, x as f64 / size as f64);
            let d = ((fy * 7.0).fract() - 0.5).powi(2) + ((fx * 7.0).fract() - 0.5).powi(2);
            g[y * size + x] = if d < 0.12 {
                200
            } else {
                (40.0 + 60.0 * fx) as u8
            };
        }
    }

    // grainbreak: encoder once, AMG with the reference defaults.
    let t = Instant::now();
    let mut p = CandlePredictor::new(&model, batch)?;
    p.set_grey(&g, size, size)?;
    let o = AmgOptions {
        points_per_side: n,
        ..Default::default()
    };
    let (masks, st) = generate_masks(&mut p, size, size, &o)?;
    let ours = t.elapsed().as_secs_f64();
    println!(
        "grainbreak AMG: {ours:.2} s (encoder {:.2} s, decoder {:.2} s, {:.4} s per prompt); {} candidates, {} kept",
        p.encode_s,
        p.decode_s,
        p.decode_s / (n * n) as f64,
        st.candidates,
        masks.len()
    );
    if skip_stock {
        return Ok(());
    }
    // candle-transformers: Sam::generate_masks on the same RGB image (no crops).
    let rgb: Vec<f32> = (0..3).flat_map(|_| g.iter().map(|&v| v as f32)).collect();
    let img = Tensor::from_vec(rgb, (3, size, size), &Device::Cpu)?;
    let t = Instant::now();
    let b = model
        .stock()
        .generate_masks(&img, n, 0, 512.0 / 1500.0, 1)?;
    let stock = t.elapsed().as_secs_f64();
    println!(
        "candle-transformers generate_masks: {stock:.2} s; {} masks",
        b.len()
    );
    println!(
        "ratio (candle-transformers / grainbreak): {:.2}x",
        stock / ours
    );
    // Both include one encoder pass of the same model on the same image; subtracting
    // grainbreak's encoder time from the peer's total isolates its prompt path (an estimate:
    // the encoder time varies with the machine's load).
    let stock_prompts = (stock - p.encode_s).max(0.0);
    println!(
        "prompt path only (peer total minus the encoder time above): candle {:.3} s/prompt, \
         grainbreak {:.3} s/prompt, ratio {:.2}x",
        stock_prompts / (n * n) as f64,
        (ours - p.encode_s) / (n * n) as f64,
        stock_prompts / (ours - p.encode_s)
    );
    Ok(())
}
