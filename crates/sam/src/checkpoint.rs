//! Loading SAM / MobileSAM checkpoints by path and recognising the variant from the tensors.
//!
//! Official checkpoints (see the crate README) are PyTorch `torch.save(state_dict)` files in the
//! zip format (`sam_vit_b_01ec64.pth`, `sam_vit_l_0b3195.pth`, `sam_vit_h_4b8939.pth`,
//! `mobile_sam.pt`); converted `.safetensors` files carry the same tensor names. The format is
//! recognised from the first bytes, not from the extension. The variant is read from the
//! tensors themselves, so a renamed file still loads:
//! - TinyViT (MobileSAM) encoders have `image_encoder.patch_embed.seq.0.c.weight`
//!   (`[32, 3, 3, 3]` for TinyViT-5M, the only TinyViT MobileSAM ships);
//! - ViT encoders have `image_encoder.patch_embed.proj.weight` of shape `[embed, 3, 16, 16]`;
//!   the depth is the number of `image_encoder.blocks.N` entries; each block's relative
//!   position table `attn.rel_pos_h` is `[2 * 64 - 1, head_dim]` for global attention over the
//!   64 x 64 token grid and `[2 * 14 - 1, head_dim]` for 14 x 14 windows, which gives the
//!   global-attention indexes and the head count (`embed / head_dim`) without a lookup table.

use crate::error::{Result, SamError};
use candle_core::{Device, Tensor};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

/// Which SAM the checkpoint holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Variant {
    /// SAM ViT-B (93.7 M parameters): embed 768, depth 12, 12 heads, global at [2, 5, 8, 11].
    VitB,
    /// SAM ViT-L: embed 1024, depth 24, 16 heads, global at [5, 11, 17, 23].
    VitL,
    /// SAM ViT-H: embed 1280, depth 32, 16 heads, global at [7, 15, 23, 31].
    VitH,
    /// A ViT encoder with other dimensions (e.g. the small random models of the tests).
    VitCustom,
    /// MobileSAM: TinyViT-5M encoder distilled from ViT-H, SAM's prompt encoder and decoder.
    MobileSam,
}

/// The encoder hyper-parameters candle-transformers' `Sam::new` needs (ignored for MobileSAM,
/// whose `Sam::new_tiny` fixes them).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ModelSpec {
    /// Which SAM.
    pub variant: Variant,
    /// Encoder width (ViT-B 768, ViT-L 1024, ViT-H 1280).
    pub embed_dim: usize,
    /// Encoder blocks (12, 24, 32).
    pub depth: usize,
    /// Attention heads per encoder block (12, 16, 16).
    pub heads: usize,
    /// Indices of the blocks with global (not windowed) attention.
    pub global_attn: Vec<usize>,
}

impl ModelSpec {
    /// SAM ViT-B, as `build_sam_vit_b` of the reference.
    pub fn vit_b() -> Self {
        Self::vit(Variant::VitB, 768, 12, 12, vec![2, 5, 8, 11])
    }
    /// SAM ViT-L, as `build_sam_vit_l`.
    pub fn vit_l() -> Self {
        Self::vit(Variant::VitL, 1024, 24, 16, vec![5, 11, 17, 23])
    }
    /// SAM ViT-H, as `build_sam_vit_h`.
    pub fn vit_h() -> Self {
        Self::vit(Variant::VitH, 1280, 32, 16, vec![7, 15, 23, 31])
    }
    /// MobileSAM (TinyViT-5M: embed dims 64, 128, 160, 320).
    pub fn mobile_sam() -> Self {
        Self {
            variant: Variant::MobileSam,
            embed_dim: 64,
            depth: 12,
            heads: 0,
            global_attn: vec![],
        }
    }
    /// A ViT encoder of any size (named after the official variant it matches, if any).
    pub fn vit_custom(
        embed_dim: usize,
        depth: usize,
        heads: usize,
        global_attn: Vec<usize>,
    ) -> Self {
        let mut s = Self::vit(Variant::VitCustom, embed_dim, depth, heads, global_attn);
        for known in [Self::vit_b(), Self::vit_l(), Self::vit_h()] {
            if (
                known.embed_dim,
                known.depth,
                known.heads,
                &known.global_attn,
            ) == (s.embed_dim, s.depth, s.heads, &s.global_attn)
            {
                s.variant = known.variant;
            }
        }
        s
    }
    fn vit(variant: Variant, embed_dim: usize, depth: usize, heads: usize, g: Vec<usize>) -> Self {
        Self {
            variant,
            embed_dim,
            depth,
            heads,
            global_attn: g,
        }
    }
    /// Human-readable name, e.g. `ViT-B (embed 768, depth 12, 12 heads, global [2, 5, 8, 11])`.
    pub fn name(&self) -> String {
        let v = match self.variant {
            Variant::VitB => "ViT-B",
            Variant::VitL => "ViT-L",
            Variant::VitH => "ViT-H",
            Variant::VitCustom => "custom ViT",
            Variant::MobileSam => return "MobileSAM (TinyViT-5M)".into(),
        };
        format!(
            "{v} (embed {}, depth {}, {} heads, global attention {:?})",
            self.embed_dim, self.depth, self.heads, self.global_attn
        )
    }
}

/// On-disk format, from the first bytes of the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Format {
    /// PyTorch zip serialisation (`torch.save` since 1.6): `archive/data.pkl` + storages.
    PyTorchZip,
    /// Hugging Face safetensors.
    Safetensors,
}

/// A checkpoint read into memory (CPU tensors), with its detected variant.
pub struct Checkpoint {
    /// The file it was read from.
    pub path: PathBuf,
    /// Its serialisation.
    pub format: Format,
    /// The variant and encoder sizes read from the tensors' names and shapes.
    pub spec: ModelSpec,
    /// Every tensor by its state-dict name, as f32 on the CPU.
    pub tensors: HashMap<String, Tensor>,
}

impl std::fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Checkpoint")
            .field("path", &self.path)
            .field("format", &self.format)
            .field("spec", &self.spec)
            .field("tensors", &self.tensors.len())
            .finish()
    }
}

fn corrupt(path: &Path, msg: impl Into<String>) -> SamError {
    SamError::Corrupt {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// Recognises the format from the first bytes.
pub fn sniff_format(path: &Path) -> Result<Format> {
    if !path.exists() {
        return Err(SamError::NotFound(path.to_path_buf()));
    }
    let mut f = std::fs::File::open(path).map_err(|e| SamError::io(path, e))?;
    let len = f.metadata().map_err(|e| SamError::io(path, e))?.len();
    let mut head = [0u8; 9];
    let n = f.read(&mut head).map_err(|e| SamError::io(path, e))?;
    if n >= 4 && head[..4] == *b"PK\x03\x04" {
        return Ok(Format::PyTorchZip);
    }
    if n >= 2 && head[0] == 0x80 && head[1] <= 5 {
        return Err(corrupt(
            path,
            "legacy (pre-1.6, non-zip) PyTorch serialisation, which candle cannot read; re-save it \
             with torch.save(torch.load(f), g) in PyTorch >= 1.6 or convert it to safetensors",
        ));
    }
    if n == 9 && head[8] == b'{' {
        let hlen = u64::from_le_bytes(head[..8].try_into().unwrap());
        if hlen.saturating_add(8) <= len {
            return Ok(Format::Safetensors);
        }
        return Err(corrupt(
            path,
            format!(
                "truncated safetensors file: the header declares {hlen} bytes but the file has {len}"
            ),
        ));
    }
    Err(corrupt(
        path,
        format!(
            "neither a PyTorch zip checkpoint nor a safetensors file ({len} bytes, starts with {:02x?})",
            &head[..n]
        ),
    ))
}

/// Checks that a safetensors file holds every byte its header promises (a download cut short
/// otherwise fails deep inside the loader, or maps garbage).
fn check_safetensors(path: &Path) -> Result<()> {
    let mut f = std::fs::File::open(path).map_err(|e| SamError::io(path, e))?;
    let len = f.metadata().map_err(|e| SamError::io(path, e))?.len();
    let mut n8 = [0u8; 8];
    f.read_exact(&mut n8).map_err(|e| SamError::io(path, e))?;
    let hlen = u64::from_le_bytes(n8);
    if hlen > 100_000_000 {
        return Err(corrupt(path, format!("safetensors header of {hlen} bytes")));
    }
    let mut header = vec![0u8; hlen as usize];
    f.read_exact(&mut header)
        .map_err(|_| corrupt(path, "truncated safetensors header"))?;
    let v: serde_json::Value = serde_json::from_slice(&header)
        .map_err(|e| corrupt(path, format!("unreadable safetensors header: {e}")))?;
    let obj = v
        .as_object()
        .ok_or_else(|| corrupt(path, "safetensors header is not a JSON object"))?;
    let mut need = 0u64;
    for (name, t) in obj {
        if name == "__metadata__" {
            continue;
        }
        let end = t
            .get("data_offsets")
            .and_then(|o| o.as_array())
            .and_then(|o| o.get(1))
            .and_then(|e| e.as_u64())
            .ok_or_else(|| corrupt(path, format!("tensor `{name}` has no data_offsets")))?;
        need = need.max(end);
    }
    let have = len - 8 - hlen;
    if have < need {
        return Err(corrupt(
            path,
            format!(
                "truncated: the header promises {need} bytes of tensor data, the file holds {have} \
                 (an interrupted download?)"
            ),
        ));
    }
    Ok(())
}

fn read_safetensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    check_safetensors(path)?;
    // SAFETY: the file is only read while the mapping lives (the tensors are copied out of it
    // before `st` is dropped); a concurrent writer would be a user error, as for any loader.
    let st = unsafe { candle_core::safetensors::MmapedSafetensors::new(path) }
        .map_err(|e| corrupt(path, format!("unreadable safetensors file: {e}")))?;
    let mut out = HashMap::new();
    for (name, _) in st.tensors() {
        let t = st
            .load(&name, &Device::Cpu)
            .map_err(|e| corrupt(path, format!("tensor `{name}`: {e}")))?;
        out.insert(name, t);
    }
    Ok(out)
}

fn read_pth(path: &Path) -> Result<HashMap<String, Tensor>> {
    // The central directory sits at the end of a zip: a truncated file fails here.
    let try_key = |key: Option<&str>| -> Result<Vec<(String, Tensor)>> {
        candle_core::pickle::read_all_with_key(path, key).map_err(|e| {
            corrupt(
                path,
                format!("not a readable PyTorch zip checkpoint (truncated or corrupt?): {e}"),
            )
        })
    };
    let mut v = try_key(None)?;
    // Training checkpoints wrap the state dict: {"model": ...} or {"state_dict": ...}.
    for key in ["model", "state_dict"] {
        if v.is_empty() {
            v = try_key(Some(key)).unwrap_or_default();
        }
    }
    if v.is_empty() {
        return Err(corrupt(
            path,
            "the PyTorch archive holds no tensors at the top level nor under `model` / `state_dict`",
        ));
    }
    Ok(v.into_iter().collect())
}

/// Removes a `module.` (DataParallel) or `model.` prefix carried by every key.
fn strip_prefix(t: HashMap<String, Tensor>) -> HashMap<String, Tensor> {
    if t.keys().any(|k| k.starts_with("image_encoder.")) {
        return t;
    }
    for p in ["module.", "model."] {
        if !t.is_empty() && t.keys().all(|k| k.starts_with(p)) {
            return t
                .into_iter()
                .map(|(k, v)| (k[p.len()..].to_string(), v))
                .collect();
        }
    }
    t
}

/// The variant of a state dict, from tensor names and shapes (see the module docs).
pub fn detect(shapes: &BTreeMap<String, Vec<usize>>) -> std::result::Result<ModelSpec, String> {
    let some_keys = || {
        let k: Vec<&str> = shapes.keys().take(5).map(|s| s.as_str()).collect();
        format!("{} tensors, e.g. {k:?}", shapes.len())
    };
    for req in [
        "mask_decoder.iou_token.weight",
        "prompt_encoder.pe_layer.positional_encoding_gaussian_matrix",
    ] {
        if !shapes.contains_key(req) {
            return Err(format!(
                "no `{req}`; a SAM state dict has image_encoder.*, prompt_encoder.* and \
                 mask_decoder.* tensors ({})",
                some_keys()
            ));
        }
    }
    if let Some(s) = shapes.get("image_encoder.patch_embed.seq.0.c.weight") {
        if s.as_slice() != [32, 3, 3, 3] {
            return Err(format!(
                "TinyViT patch embedding of shape {s:?}: only TinyViT-5M (MobileSAM, [32, 3, 3, 3]) \
                 is supported"
            ));
        }
        return Ok(ModelSpec::mobile_sam());
    }
    let Some(pe) = shapes.get("image_encoder.patch_embed.proj.weight") else {
        return Err(format!(
            "neither a ViT (`image_encoder.patch_embed.proj.weight`) nor a TinyViT \
             (`image_encoder.patch_embed.seq.0.c.weight`) image encoder ({})",
            some_keys()
        ));
    };
    if pe.len() != 4 || pe[1] != 3 || pe[2] != 16 || pe[3] != 16 || pe[0] == 0 {
        return Err(format!(
            "ViT patch embedding of shape {pe:?}, expected [embed, 3, 16, 16]"
        ));
    }
    let embed = pe[0];
    let blocks: BTreeSet<usize> = shapes
        .keys()
        .filter_map(|k| k.strip_prefix("image_encoder.blocks."))
        .filter_map(|r| r.split_once('.').and_then(|(n, _)| n.parse().ok()))
        .collect();
    let depth = blocks.len();
    if depth == 0 || blocks.iter().next_back() != Some(&(depth - 1)) {
        return Err(format!(
            "ViT blocks {blocks:?} are not numbered 0..depth without gaps"
        ));
    }
    let (mut global, mut head_dim) = (Vec::new(), None);
    for i in 0..depth {
        let key = format!("image_encoder.blocks.{i}.attn.rel_pos_h");
        let s = shapes
            .get(&key)
            .ok_or_else(|| format!("no `{key}` (SAM's ViT uses relative positions)"))?;
        if s.len() != 2 || s[1] == 0 {
            return Err(format!("`{key}` has shape {s:?}, expected [L, head_dim]"));
        }
        match s[0] {
            127 => global.push(i),
            27 => {}
            l => {
                return Err(format!(
                    "`{key}` has {l} rows: neither global (127 = 2 * 64 - 1) nor 14 x 14 \
                     windowed (27) attention"
                ))
            }
        }
        if *head_dim.get_or_insert(s[1]) != s[1] {
            return Err(format!(
                "`{key}`: head dim {} differs from block 0's {:?}",
                s[1], head_dim
            ));
        }
    }
    let hd = head_dim.unwrap();
    if embed % hd != 0 {
        return Err(format!(
            "embed {embed} is not a multiple of the head dim {hd}"
        ));
    }
    Ok(ModelSpec::vit_custom(embed, depth, embed / hd, global))
}

impl Checkpoint {
    /// Reads a checkpoint and detects its variant. Errors name the file and say what is wrong:
    /// missing, truncated, not a checkpoint, not a SAM layout.
    pub fn open(path: &Path) -> Result<Self> {
        let format = sniff_format(path)?;
        let tensors = match format {
            Format::Safetensors => read_safetensors(path)?,
            Format::PyTorchZip => read_pth(path)?,
        };
        let tensors = strip_prefix(tensors);
        let shapes: BTreeMap<String, Vec<usize>> = tensors
            .iter()
            .map(|(k, v)| (k.clone(), v.dims().to_vec()))
            .collect();
        let spec = detect(&shapes).map_err(|msg| SamError::UnknownLayout {
            path: path.to_path_buf(),
            msg,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            format,
            spec,
            tensors,
        })
    }

    /// Number of parameters (elements of all tensors).
    pub fn n_params(&self) -> usize {
        self.tensors.values().map(|t| t.elem_count()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shapes that matter for detection in an official ViT state dict (the other tensors
    /// do not change the answer).
    fn vit_shapes(
        embed: usize,
        depth: usize,
        heads: usize,
        global: &[usize],
    ) -> BTreeMap<String, Vec<usize>> {
        let mut m = BTreeMap::new();
        m.insert("mask_decoder.iou_token.weight".into(), vec![1, 256]);
        m.insert(
            "prompt_encoder.pe_layer.positional_encoding_gaussian_matrix".into(),
            vec![2, 128],
        );
        m.insert(
            "image_encoder.patch_embed.proj.weight".into(),
            vec![embed, 3, 16, 16],
        );
        for i in 0..depth {
            let l = if global.contains(&i) { 127 } else { 27 };
            m.insert(
                format!("image_encoder.blocks.{i}.attn.rel_pos_h"),
                vec![l, embed / heads],
            );
            m.insert(
                format!("image_encoder.blocks.{i}.attn.rel_pos_w"),
                vec![l, embed / heads],
            );
            m.insert(
                format!("image_encoder.blocks.{i}.norm1.weight"),
                vec![embed],
            );
        }
        m
    }

    #[test]
    fn detects_the_official_vits() {
        for want in [ModelSpec::vit_b(), ModelSpec::vit_l(), ModelSpec::vit_h()] {
            let s = vit_shapes(want.embed_dim, want.depth, want.heads, &want.global_attn);
            assert_eq!(detect(&s).unwrap(), want);
        }
    }

    #[test]
    fn detects_mobile_sam_and_rejects_other_tinyvits() {
        let mut m = vit_shapes(64, 1, 1, &[]);
        m.remove("image_encoder.patch_embed.proj.weight");
        m.insert(
            "image_encoder.patch_embed.seq.0.c.weight".into(),
            vec![32, 3, 3, 3],
        );
        assert_eq!(detect(&m).unwrap().variant, Variant::MobileSam);
        m.insert(
            "image_encoder.patch_embed.seq.0.c.weight".into(),
            vec![48, 3, 3, 3],
        );
        assert!(detect(&m).unwrap_err().contains("TinyViT-5M"));
    }

    #[test]
    fn rejects_broken_layouts() {
        let mut m = vit_shapes(768, 12, 12, &[2, 5, 8, 11]);
        m.remove("image_encoder.blocks.4.attn.rel_pos_h");
        m.remove("image_encoder.blocks.4.attn.rel_pos_w");
        m.remove("image_encoder.blocks.4.norm1.weight");
        assert!(detect(&m).unwrap_err().contains("without gaps"));
        let mut m = vit_shapes(768, 12, 12, &[2, 5, 8, 11]);
        m.remove("mask_decoder.iou_token.weight");
        assert!(detect(&m)
            .unwrap_err()
            .contains("mask_decoder.iou_token.weight"));
        let mut m = vit_shapes(768, 12, 12, &[2, 5, 8, 11]);
        m.insert(
            "image_encoder.patch_embed.proj.weight".into(),
            vec![768, 3, 14, 14],
        );
        assert!(detect(&m).unwrap_err().contains("[embed, 3, 16, 16]"));
    }
}
