//! The real SAM behind grainbreak's automatic mask generator
//! (`grainbreak_segment::stitch::amg::generator::MaskPredictor`): the image embedding is
//! computed once per slice ([`CandlePredictor::set_grey`]), the prompts of each AMG batch are
//! decoded by [`crate::decoder::FastDecoder`] in chunks of `decode_batch` prompts (the chunk
//! bounds the memory of the per-prompt image tokens: about 40 MB per prompt).

use crate::decoder::ImageCache;
use crate::error::{Result, SamError};
use crate::model::SamModel;
use candle_core::Tensor;
use grainbreak_segment::stitch::amg::generator::{MaskPredictor, Prediction};
use grainbreak_segment::SegmentError;

/// SAM with a cached image, answering point prompts.
pub struct CandlePredictor<'m> {
    model: &'m SamModel,
    image: Option<ImageCache>,
    decode_batch: usize,
    /// Seconds spent in the image encoder and in the decoder since creation.
    pub encode_s: f64,
    /// Seconds spent in the decoder since creation.
    pub decode_s: f64,
}

impl<'m> CandlePredictor<'m> {
    /// `decode_batch` prompts are decoded together (>= 1; 16 keeps the batch near 0.6 GB).
    pub fn new(model: &'m SamModel, decode_batch: usize) -> Result<Self> {
        if decode_batch == 0 {
            return Err(SamError::InvalidParameter {
                name: "decode_batch",
                reason: "must be >= 1".into(),
            });
        }
        Ok(Self {
            model,
            image: None,
            decode_batch,
            encode_s: 0.0,
            decode_s: 0.0,
        })
    }

    /// Runs the image encoder on an 8-bit grey slice (`h` x `w`, any size) and caches the
    /// prompt-independent part of the decoder.
    pub fn set_grey(&mut self, grey: &[u8], h: usize, w: usize) -> Result<()> {
        let t = std::time::Instant::now();
        let emb = self.model.embed_grey(grey, h, w)?;
        self.encode_s += t.elapsed().as_secs_f64();
        self.set_embedding(&emb)
    }

    /// Uses a precomputed image embedding (1, 256, 64, 64).
    pub fn set_embedding(&mut self, emb: &Tensor) -> Result<()> {
        self.image = Some(self.model.decoder.prepare(emb)?);
        Ok(())
    }

    /// Decodes prompts (1024-frame coordinates): per prompt the three low-res logit maps
    /// (row-major 256 x 256) and predicted IoUs.
    pub fn decode(&mut self, points: &[[f64; 2]]) -> Result<Vec<Prediction>> {
        let img = self.image.as_ref().ok_or(SamError::InvalidParameter {
            name: "predictor",
            reason: "no image set (call set_grey first)".into(),
        })?;
        let t = std::time::Instant::now();
        let mut out = Vec::with_capacity(points.len());
        for chunk in points.chunks(self.decode_batch) {
            let (m, iou) = self.model.decoder.decode_raw(img, chunk)?;
            const P: usize = 256 * 256;
            for i in 0..chunk.len() {
                let s = |k: usize| m[(i * 3 + k) * P..(i * 3 + k + 1) * P].to_vec();
                out.push(Prediction {
                    low_res_logits: [s(0), s(1), s(2)],
                    iou: [iou[i * 3], iou[i * 3 + 1], iou[i * 3 + 2]],
                });
            }
        }
        self.decode_s += t.elapsed().as_secs_f64();
        Ok(out)
    }
}

impl MaskPredictor for CandlePredictor<'_> {
    fn predict(&mut self, points: &[[f64; 2]]) -> grainbreak_segment::Result<Vec<Prediction>> {
        self.decode(points)
            .map_err(|e| SegmentError::InvalidParameter {
                name: "sam predictor",
                reason: e.to_string(),
            })
    }
}
