//! Side-by-side timing of automatic mask generation on one slice: candle-transformers' own
//! `Sam::generate_masks` against grainbreak's AMG (`generate_masks` through
//! `CandlePredictor`), same random weights, same image, same point grid, both including the
//! image encoder (each its own: grainbreak's CPU TinyViT for MobileSAM, candle's for ViT-B).
//! Prints both times and the ratio, and candle's encoder timed alone on the same image.
//! Run through `bench/sam/run.sh`.
//!
//! Usage: amg_bench [--variant mobile|vit-b] [--points-per-side N] [--size PIXELS]
//!                  [--decode-batch B] [--skip-stock] [--lowered]
//!                  [--slices K --slice-workers W]
//!
//! `--lowered` also times grainbreak's AMG with the predicted-IoU and stability filters off
//! (every mask upsampled to full resolution, thresholded, boxed and NMS'd: with random weights
//! no mask passes the defaults, so the default run times no post-processing). The peer's
//! thresholds are constants in candle-transformers 0.11 (`PRED_IOU_THRESH`,
//! `STABILITY_SCORE_THRESHOLD` in `segment_anything/sam.rs`) and its post-processing works on
//! the 256 x 256 low-res masks without NMS, so the peer runs unchanged: the lowered ratio is
//! a lower bound of the like-for-like one.
//!
//! `--slices K --slice-workers W` times grainbreak's volume driver (`segment_volume_sam`:
//! window, per-slice encoder + AMG + label policy, stitching) on K different 1024 x 1024
//! slices with W slices in flight, and reports seconds per slice against the peer's one
//! slice (candle-transformers' `generate_masks` works on one image).

use candle_core::{Device, Tensor};
use grainbreak_sam::checkpoint::ModelSpec;
use grainbreak_sam::random::{random_state_dict, write_safetensors};
use grainbreak_sam::{
    segment_volume_sam, CandlePredictor, DeviceChoice, SamModel, SamVolumeOptions,
};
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
    let lowered = args.iter().any(|a| a == "--lowered");
    let n_slices: usize = get("--slices", "1").parse()?;
    let workers: usize = get("--slice-workers", "1").parse()?;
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
    // A grey image with some structure: discs on a gradient (slice k shifted by k pixels).
    let image = |k: usize| -> Vec<u8> {
        let mut g = vec![0u8; size * size];
        for y in 0..size {
            for x in 0..size {
                let (fy, fx) = (
                    (y + k) as f64 / size as f64,
                    (x + 2 * k) as f64 / size as f64,
                );
                let d = ((fy * 7.0).fract() - 0.5).powi(2) + ((fx * 7.0).fract() - 0.5).powi(2);
                g[y * size + x] = if d < 0.12 {
                    200
                } else {
                    (40.0 + 60.0 * fx.min(1.0)) as u8
                };
            }
        }
        g
    };
    let g = image(0);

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
    let mut lowered_s = None;
    if lowered {
        // Same embedding (cached in the predictor), filters off: all 3 n^2 masks are
        // post-processed; the encoder time of the first run is added.
        let lo = AmgOptions {
            pred_iou_thresh: 0.0,
            stability_score_thresh: 0.0,
            ..o
        };
        let t = Instant::now();
        let (masks, st) = generate_masks(&mut p, size, size, &lo)?;
        let amg = t.elapsed().as_secs_f64();
        println!(
            "grainbreak AMG, filters off: {:.2} s (encoder {:.2} s + AMG {amg:.2} s); {} candidates, \
             {} after NMS",
            p.encode_s + amg,
            p.encode_s,
            st.candidates,
            masks.len()
        );
        lowered_s = Some(p.encode_s + amg);
    }
    let mut per_slice = None;
    if n_slices > 1 || workers > 1 {
        let mut vol = Vec::with_capacity(n_slices * size * size);
        for k in 0..n_slices {
            vol.extend(image(k));
        }
        let so = SamVolumeOptions {
            amg: o,
            decode_batch: batch,
            slice_workers: workers,
            ..Default::default()
        };
        let t = Instant::now();
        let (_, sum) = segment_volume_sam(
            &vol,
            [n_slices, size, size],
            [1e-5; 3],
            &model,
            &so,
            &|_, _| {},
        )?;
        let wall = t.elapsed().as_secs_f64();
        let enc: f64 = sum.slices.iter().map(|s| s.encode_s).sum();
        println!(
            "grainbreak volume driver: {n_slices} slices, {workers} in flight: {wall:.2} s, \
             {:.2} s per slice (encoder {:.2} s per slice, each slice's own wall time)",
            wall / n_slices as f64,
            enc / n_slices as f64
        );
        per_slice = Some(wall / n_slices as f64);
    }
    if skip_stock {
        return Ok(());
    }
    // candle-transformers' encoder alone on the same image (the peer's generate_masks runs it
    // once inside), for the encoder ratio and the prompt-path estimate below.
    let (rs, rh, rw) = grainbreak_sam::model::resize_longest_side(&g, size, size)?;
    let rgb8: Vec<u8> = rs.iter().flat_map(|&v| [v, v, v]).collect();
    let t = Instant::now();
    model.embed_resized_rgb_candle(&rgb8, rh, rw)?;
    let stock_enc = t.elapsed().as_secs_f64();
    println!(
        "candle-transformers encoder alone: {stock_enc:.2} s (grainbreak's {:.2} s, {:.2}x)",
        p.encode_s,
        stock_enc / p.encode_s
    );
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
    if let Some(l) = lowered_s {
        println!(
            "ratio with grainbreak's filters off (peer unchanged): {:.2}x",
            stock / l
        );
    }
    if let Some(ps) = per_slice {
        println!(
            "ratio per slice, {workers} slices in flight (peer: one slice): {:.2}x",
            stock / ps
        );
    }
    // The peer's total minus its encoder time measured above isolates its prompt path (an
    // estimate: the encoder time varies with the machine's load).
    let stock_prompts = (stock - stock_enc).max(0.0);
    println!(
        "prompt path only (peer total minus its encoder time above): candle {:.3} s/prompt, \
         grainbreak {:.3} s/prompt, ratio {:.2}x",
        stock_prompts / (n * n) as f64,
        (ours - p.encode_s) / (n * n) as f64,
        stock_prompts / (ours - p.encode_s)
    );
    Ok(())
}
