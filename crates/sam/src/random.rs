//! Random-weight SAM checkpoints in the official tensor layout. No real weights can be
//! downloaded on the build machines, and random weights cost the same FLOPs, so the tests and
//! the benchmark build their models here. The tensor names and shapes are exactly those
//! candle-transformers' `Sam::new` / `Sam::new_tiny` read (recorded by building the model on
//! a `VarMap`), which are the names of the official PyTorch state dicts; buffers the official
//! files carry but candle recomputes (TinyViT's `attention_bias_idxs`) are not written.
//!
//! Values are drawn from a seeded ChaCha8 stream in name order, so a seed gives the same file
//! on every machine: linear/conv weights uniform in +-1/sqrt(fan_in) (PyTorch's default
//! scale), norm scales 1 +- 0.1, biases +-0.05, running variances in [0.5, 1.5], learned
//! embeddings in [-1, 1], SAM's random-Fourier matrix standard normal (as the reference
//! initialises it).

use crate::checkpoint::ModelSpec;
use crate::error::Result;
use crate::model::build_sam;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::path::Path;

fn is_embedding(name: &str) -> bool {
    [
        "iou_token.weight",
        "mask_tokens.weight",
        "not_a_point_embed.weight",
        "no_mask_embed.weight",
    ]
    .iter()
    .any(|s| name.ends_with(s))
        || name.contains("point_embeddings.")
}

fn fill(name: &str, dims: &[usize], rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n: usize = dims.iter().product();
    let mut u = |a: f32, b: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(a..b)).collect() };
    if name.ends_with("positional_encoding_gaussian_matrix") {
        // Box-Muller from the same stream.
        let v = u(f32::EPSILON, 1.0);
        return v
            .chunks(2)
            .flat_map(|c| {
                let (a, b) = (c[0], *c.get(1).unwrap_or(&0.5));
                let r = (-2.0 * a.ln()).sqrt();
                let t = 2.0 * std::f32::consts::PI * b;
                [r * t.cos(), r * t.sin()]
            })
            .take(n)
            .collect();
    }
    if name.ends_with("running_var") {
        return u(0.5, 1.5);
    }
    if name.ends_with("running_mean") {
        return u(-0.1, 0.1);
    }
    if is_embedding(name) || name.ends_with("pos_embed") {
        return if name.ends_with("pos_embed") {
            u(-0.1, 0.1)
        } else {
            u(-1.0, 1.0)
        };
    }
    if name.contains("rel_pos") || name.ends_with("attention_biases") {
        return u(-0.1, 0.1);
    }
    if dims.len() == 1 {
        return if name.ends_with("weight") {
            u(0.9, 1.1)
        } else {
            u(-0.05, 0.05)
        };
    }
    let fan_in: usize = dims[1..].iter().product::<usize>().max(1);
    let a = 1.0 / (fan_in as f32).sqrt();
    u(-a, a)
}

/// A random state dict for `spec`, sorted by name.
pub fn random_state_dict(spec: &ModelSpec, seed: u64) -> Result<Vec<(String, Tensor)>> {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    build_sam(spec, vb)?;
    let data = vm.data().lock().expect("VarMap lock poisoned");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let dims = data[name].dims().to_vec();
        let v = fill(name, &dims, &mut rng);
        out.push((name.clone(), Tensor::from_vec(v, dims, &Device::Cpu)?));
    }
    Ok(out)
}

/// Writes tensors as a safetensors file, atomically.
pub fn write_safetensors(path: &Path, tensors: &[(String, Tensor)]) -> Result<()> {
    let map: HashMap<String, Tensor> = tensors.iter().cloned().collect();
    let tmp = path.with_extension(format!("safetensors.tmp{}", std::process::id()));
    candle_core::safetensors::save(&map, &tmp)?;
    std::fs::rename(&tmp, path).map_err(|e| crate::SamError::io(path, e))
}

/// A small ViT of the SAM layout for tests: embed 64, depth 2, 2 heads, global attention in
/// block 1 (the neck, prompt encoder and decoder are full size).
pub fn tiny_vit_spec() -> ModelSpec {
    ModelSpec::vit_custom(64, 2, 2, vec![1])
}
