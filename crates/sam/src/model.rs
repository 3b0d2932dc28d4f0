//! The network: candle-transformers' `segment_anything::Sam` for the image encoder of ViT-B/L/H
//! (`Sam::new`), grainbreak's [`TinyVitCpu`] for MobileSAM's TinyViT on the CPU (candle's
//! `Sam::new_tiny` encoder on other devices and for comparisons), grainbreak's
//! [`FastDecoder`] for the prompts, and the reference image preprocessing.

use crate::checkpoint::{Checkpoint, ModelSpec, Variant};
use crate::decoder::FastDecoder;
use crate::error::{Result, SamError};
use crate::options::SamOptions;
use crate::tinyvit::TinyVitCpu;
use crate::vit::VitCpu;
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::segment_anything::sam::Sam;
use std::path::Path;

pub use crate::consts::IMG;

/// Where the network runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum DeviceChoice {
    /// The CPU (grainbreak's own encoder and decoder paths).
    Cpu,
    /// CUDA device `n` (needs the crate's `cuda` feature).
    Cuda(usize),
}

impl DeviceChoice {
    /// Parses `cpu`, `cuda` or `cuda:N`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim() {
            "cpu" => Ok(DeviceChoice::Cpu),
            "cuda" | "gpu" => Ok(DeviceChoice::Cuda(0)),
            t => match t.strip_prefix("cuda:").and_then(|n| n.parse().ok()) {
                Some(n) => Ok(DeviceChoice::Cuda(n)),
                None => Err(SamError::InvalidParameter {
                    name: "device",
                    reason: format!("`{s}`: use cpu, cuda or cuda:N"),
                }),
            },
        }
    }

    /// The candle device; CUDA only in a build with the `cuda` feature and a GPU.
    pub fn device(&self) -> Result<Device> {
        match self {
            DeviceChoice::Cpu => Ok(Device::Cpu),
            DeviceChoice::Cuda(n) => {
                if !candle_core::utils::cuda_is_available() {
                    return Err(SamError::InvalidParameter {
                        name: "device",
                        reason: "CUDA requested but this build has no CUDA support: rebuild with \
                                 `--features cuda`"
                            .into(),
                    });
                }
                Ok(Device::new_cuda(*n)?)
            }
        }
    }
}

/// A loaded SAM: encoder, prompt decoder, variant, device.
pub struct SamModel {
    sam: Sam,
    /// MobileSAM's encoder as fused CPU passes (CPU device only; `None` for ViT-B/L/H).
    tiny_cpu: Option<TinyVitCpu>,
    /// ViT-B/L/H's encoder with grainbreak's attention core (CPU device only).
    vit_cpu: Option<VitCpu>,
    /// Prompt encoder and mask decoder ([`FastDecoder`]).
    pub decoder: FastDecoder,
    /// Variant and encoder sizes of the checkpoint.
    pub spec: ModelSpec,
    /// Where the network runs.
    pub device: Device,
    /// Parameters in the checkpoint.
    pub n_params: usize,
    /// Engine choices ([`SamModel::set_options`]).
    options: SamOptions,
}

/// Builds candle-transformers' `Sam` for a spec.
pub fn build_sam(spec: &ModelSpec, vb: VarBuilder) -> candle_core::Result<Sam> {
    match spec.variant {
        Variant::MobileSam => Sam::new_tiny(vb),
        _ => Sam::new(
            spec.embed_dim,
            spec.depth,
            spec.heads,
            &spec.global_attn,
            vb,
        ),
    }
}

impl SamModel {
    /// Loads a checkpoint file (`.pth` / `.pt` / `.safetensors`) and builds the network on
    /// `device`.
    pub fn load(path: &Path, device: DeviceChoice) -> Result<Self> {
        Self::from_checkpoint(Checkpoint::open(path)?, device)
    }

    /// Builds the network from an opened checkpoint. A missing tensor or a wrong shape is
    /// reported with the tensor's name and both shapes.
    pub fn from_checkpoint(ck: Checkpoint, device: DeviceChoice) -> Result<Self> {
        let dev = device.device()?;
        let n_params = ck.n_params();
        let mismatch = |e: candle_core::Error| SamError::Mismatch {
            path: ck.path.clone(),
            variant: ck.spec.name(),
            msg: e.to_string(),
        };
        let vb = VarBuilder::from_tensors(ck.tensors.clone(), DType::F32, &dev);
        let sam = build_sam(&ck.spec, vb.clone()).map_err(mismatch)?;
        let tiny_cpu = if ck.spec.variant == Variant::MobileSam && dev.is_cpu() {
            Some(TinyVitCpu::new(vb.pp("image_encoder")).map_err(mismatch)?)
        } else {
            None
        };
        let vit_cpu = if ck.spec.variant != Variant::MobileSam && dev.is_cpu() {
            let s = &ck.spec;
            Some(
                VitCpu::new(
                    s.embed_dim,
                    s.depth,
                    s.heads,
                    &s.global_attn,
                    vb.pp("image_encoder"),
                )
                .map_err(mismatch)?,
            )
        } else {
            None
        };
        let decoder = FastDecoder::new(vb).map_err(mismatch)?;
        Ok(Self {
            sam,
            tiny_cpu,
            vit_cpu,
            decoder,
            spec: ck.spec.clone(),
            device: dev,
            n_params,
            options: SamOptions::default(),
        })
    }

    /// Sets the engine choices (encoder implementation, decoder kernels, profiling); they
    /// change how the masks are computed, not what they are.
    pub fn set_options(&mut self, options: SamOptions) {
        self.options = options;
        self.decoder.portable_kernels = options.portable_kernels;
        self.decoder.profile = options.profile;
    }

    /// The engine choices in force.
    pub fn options(&self) -> SamOptions {
        self.options
    }

    /// candle-transformers' own model (the stock decoder and `generate_masks`, for
    /// comparisons).
    pub fn stock(&self) -> &Sam {
        &self.sam
    }

    /// Image embedding (1, 256, 64, 64) of an 8-bit RGB image already resized so that its
    /// longest side is 1024 (`rgb` interleaved, `h` x `w` x 3): `Sam::embeddings` normalises
    /// with the pixel mean/std and zero-pads to 1024 x 1024 as the reference `preprocess`.
    /// On the CPU, MobileSAM runs grainbreak's [`TinyVitCpu`] and ViT-B/L/H grainbreak's
    /// [`VitCpu`]; other devices candle's encoder, and so does
    /// [`SamOptions::candle_encoder`] (A/B timing).
    pub fn embed_resized_rgb(&self, rgb: &[u8], h: usize, w: usize) -> Result<Tensor> {
        let t = self.image_tensor(rgb, h, w)?;
        if !self.options.candle_encoder {
            if let Some(enc) = &self.tiny_cpu {
                return Ok(enc.forward(&self.sam.preprocess(&t)?)?);
            }
            if let Some(enc) = &self.vit_cpu {
                return Ok(enc.forward(&self.sam.preprocess(&t)?.unsqueeze(0)?)?);
            }
        }
        Ok(self.sam.embeddings(&t)?)
    }

    /// The same embedding by candle-transformers' own encoder (`Sam::embeddings`), for
    /// comparisons with [`SamModel::embed_resized_rgb`].
    pub fn embed_resized_rgb_candle(&self, rgb: &[u8], h: usize, w: usize) -> Result<Tensor> {
        let t = self.image_tensor(rgb, h, w)?;
        Ok(self.sam.embeddings(&t)?)
    }

    /// Whether the encoder is grainbreak's CPU TinyViT (else candle's).
    pub fn uses_cpu_tinyvit(&self) -> bool {
        self.tiny_cpu.is_some()
    }

    /// Whether the encoder is grainbreak's CPU ViT (ViT-B/L/H on the CPU).
    pub fn uses_cpu_vit(&self) -> bool {
        self.vit_cpu.is_some()
    }

    fn image_tensor(&self, rgb: &[u8], h: usize, w: usize) -> Result<Tensor> {
        if rgb.len() != h * w * 3 || h == 0 || w == 0 || h > IMG || w > IMG || h.max(w) != IMG {
            return Err(SamError::InvalidParameter {
                name: "image",
                reason: format!(
                    "{} bytes for {h} x {w} x 3; the longest side must be {IMG}",
                    rgb.len()
                ),
            });
        }
        let mut chw = vec![0f32; 3 * h * w];
        for (i, px) in rgb.chunks_exact(3).enumerate() {
            for c in 0..3 {
                chw[c * h * w + i] = px[c] as f32;
            }
        }
        Ok(Tensor::from_vec(chw, (3, h, w), &self.device)?)
    }

    /// Image embedding of an 8-bit grey slice of any size (see [`resize_longest_side`]).
    pub fn embed_grey(&self, grey: &[u8], h: usize, w: usize) -> Result<Tensor> {
        let (r, rh, rw) = resize_longest_side(grey, h, w)?;
        let rgb: Vec<u8> = r.iter().flat_map(|&v| [v, v, v]).collect();
        self.embed_resized_rgb(&rgb, rh, rw)
    }
}

/// Weights of PIL's bilinear resampling along one axis (`ImagingResample` with the triangle
/// filter): the filter is stretched by the downscaling factor, which antialiases; each output
/// sample is a normalised weighted sum over [xmin, xmin + weights.len()).
fn pil_coeffs(n_in: usize, n_out: usize) -> Vec<(usize, Vec<f64>)> {
    let scale = n_in as f64 / n_out as f64;
    let fscale = scale.max(1.0);
    let support = fscale; // bilinear support 1.0
    (0..n_out)
        .map(|i| {
            let center = (i as f64 + 0.5) * scale;
            let xmin = ((center - support + 0.5).floor().max(0.0)) as usize;
            let xmax = ((center + support + 0.5).floor() as usize).min(n_in);
            let mut w: Vec<f64> = (xmin..xmax)
                .map(|x| {
                    let t = ((x as f64 - center + 0.5) / fscale).abs();
                    (1.0 - t).max(0.0)
                })
                .collect();
            let s: f64 = w.iter().sum();
            if s > 0.0 {
                w.iter_mut().for_each(|v| *v /= s);
            }
            (xmin, w)
        })
        .collect()
}

/// The reference `ResizeLongestSide.apply_image`: the longest side becomes 1024, the other
/// `int(v * 1024 / long + 0.5)`, resampled as PIL's `Image.resize(..., BILINEAR)` (which
/// torchvision's `resize` calls on PIL images): horizontal pass, then vertical, each rounded
/// to 8 bits as PIL does (PIL's fixed-point arithmetic can differ by one grey level).
pub fn resize_longest_side(grey: &[u8], h: usize, w: usize) -> Result<(Vec<u8>, usize, usize)> {
    if grey.len() != h * w || h == 0 || w == 0 {
        return Err(SamError::InvalidParameter {
            name: "image",
            reason: format!("{} pixels for {h} x {w}", grey.len()),
        });
    }
    let (oh, ow) = grainbreak_segment::stitch::amg::geometry::preprocess_shape(h, w, IMG)?;
    let cx = pil_coeffs(w, ow);
    let cy = pil_coeffs(h, oh);
    let round = |v: f64| v.round().clamp(0.0, 255.0) as u8;
    let mut tmp = vec![0u8; h * ow];
    for y in 0..h {
        let row = &grey[y * w..(y + 1) * w];
        for (x, (x0, k)) in cx.iter().enumerate() {
            let s: f64 = k.iter().zip(&row[*x0..]).map(|(a, &b)| a * b as f64).sum();
            tmp[y * ow + x] = round(s);
        }
    }
    let mut out = vec![0u8; oh * ow];
    for (y, (y0, k)) in cy.iter().enumerate() {
        for x in 0..ow {
            let s: f64 = k
                .iter()
                .enumerate()
                .map(|(j, a)| a * tmp[(y0 + j) * ow + x] as f64)
                .sum();
            out[y * ow + x] = round(s);
        }
    }
    Ok((out, oh, ow))
}

#[cfg(test)]
mod tests {
    use super::resize_longest_side;

    /// Downscaling by 2: PIL's stretched triangle gives the weights [1, 3, 3, 1] / 8.
    #[test]
    fn pil_bilinear_downscale_weights() {
        let (h, w) = (2, 2048);
        let mut g = vec![0u8; h * w];
        g[1000] = 255;
        g[w + 1000] = 255;
        let (r, rh, rw) = resize_longest_side(&g, h, w).unwrap();
        assert_eq!((rh, rw), (1, 1024));
        assert_eq!(r[500], 96); // 255 * 3 / 8 = 95.6
        assert_eq!(r[499], 32); // 255 / 8 = 31.9
        assert_eq!(r[501], 0);
        assert_eq!(r[498], 0);
    }

    /// Upscaling: plain half-pixel bilinear; a ramp stays a ramp (away from the clamped edges).
    #[test]
    fn pil_bilinear_upscale_is_half_pixel_linear() {
        let (h, w) = (4, 256);
        let g: Vec<u8> = (0..h * w).map(|i| (i % w) as u8).collect();
        let (r, rh, rw) = resize_longest_side(&g, h, w).unwrap();
        assert_eq!((rh, rw), (16, 1024));
        for x in 2..1020 {
            let want = (x as f64 + 0.5) / 4.0 - 0.5;
            assert!((r[5 * rw + x] as f64 - want).abs() <= 0.5 + 1e-9, "x {x}");
        }
        assert!(resize_longest_side(&g, h, w + 1).is_err());
    }
}
