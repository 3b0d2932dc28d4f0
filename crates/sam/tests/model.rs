//! The real network on random weights in the official layout: checkpoint loading (both
//! formats) and variant detection, clear errors for bad files, the full model end to end
//! (shapes, determinism), grainbreak's decoder against candle-transformers' stock decoder, and
//! AMG and the volume driver through the real predictor.

use candle_core::{Device, Tensor};
use grainbreak_sam::checkpoint::{Checkpoint, Format, ModelSpec, Variant};
use grainbreak_sam::decoder::Gelu;
use grainbreak_sam::model::resize_longest_side;
use grainbreak_sam::random::{random_state_dict, tiny_vit_spec, write_safetensors};
use grainbreak_sam::{pth, CandlePredictor, DeviceChoice, SamError, SamModel};
use grainbreak_segment::stitch::amg::generator::{generate_masks, AmgOptions, AmgStats};
use std::path::PathBuf;
use std::sync::OnceLock;

struct Fixture {
    _dir: tempfile::TempDir,
    mobile_path: PathBuf,
    mobile: SamModel,
    vit_path: PathBuf,
    vit: SamModel,
    vit_tensors: Vec<(String, Tensor)>,
}

/// One random MobileSAM (safetensors) and one small random ViT (.pth) shared by the tests.
fn fx() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let mobile_path = dir.path().join("mobile_sam.safetensors");
        write_safetensors(
            &mobile_path,
            &random_state_dict(&ModelSpec::mobile_sam(), 7).unwrap(),
        )
        .unwrap();
        let vit_path = dir.path().join("tiny_vit.pth");
        let vit_tensors = random_state_dict(&tiny_vit_spec(), 11).unwrap();
        pth::write_state_dict(&vit_path, &vit_tensors).unwrap();
        let mobile = SamModel::load(&mobile_path, DeviceChoice::Cpu).unwrap();
        let vit = SamModel::load(&vit_path, DeviceChoice::Cpu).unwrap();
        Fixture {
            _dir: dir,
            mobile_path,
            mobile,
            vit_path,
            vit,
            vit_tensors,
        }
    })
}

/// A grey test image: bright discs on a dark background.
fn discs(h: usize, w: usize) -> Vec<u8> {
    let c = [(0.3, 0.3, 0.18), (0.65, 0.6, 0.22), (0.3, 0.75, 0.12)];
    let mut g = vec![30u8; h * w];
    for y in 0..h {
        for x in 0..w {
            let (fy, fx) = (y as f64 / h as f64, x as f64 / w as f64);
            if c.iter()
                .any(|&(cy, cx, r)| (fy - cy).powi(2) + (fx - cx).powi(2) < r * r)
            {
                g[y * w + x] = 200;
            }
        }
    }
    g
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

fn max_abs(a: &Tensor) -> f32 {
    a.abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

#[test]
fn detects_mobile_sam_from_safetensors() {
    let f = fx();
    let ck = Checkpoint::open(&f.mobile_path).unwrap();
    assert_eq!(ck.format, Format::Safetensors);
    assert_eq!(ck.spec.variant, Variant::MobileSam);
    // TinyViT-5M encoder + SAM prompt encoder / decoder: ~10 M (MobileSAM: 9.66 M weights,
    // plus the batch-norm running statistics counted here).
    let n = ck.n_params();
    assert!((9_000_000..11_000_000).contains(&n), "{n} parameters");
    assert_eq!(f.mobile.spec.variant, Variant::MobileSam);
}

#[test]
fn detects_vit_from_pth_and_reads_the_values_back() {
    let f = fx();
    let ck = Checkpoint::open(&f.vit_path).unwrap();
    assert_eq!(ck.format, Format::PyTorchZip);
    assert_eq!(ck.spec, ModelSpec::vit_custom(64, 2, 2, vec![1]));
    assert_eq!(ck.tensors.len(), f.vit_tensors.len());
    for (name, t) in &f.vit_tensors {
        let r = &ck.tensors[name];
        assert_eq!(r.dims(), t.dims(), "{name}");
        assert_eq!(max_abs_diff(r, t), 0.0, "{name}");
    }
}

#[test]
fn official_vit_specs_are_named() {
    for (s, v) in [
        (
            ModelSpec::vit_custom(768, 12, 12, vec![2, 5, 8, 11]),
            Variant::VitB,
        ),
        (
            ModelSpec::vit_custom(1024, 24, 16, vec![5, 11, 17, 23]),
            Variant::VitL,
        ),
        (
            ModelSpec::vit_custom(1280, 32, 16, vec![7, 15, 23, 31]),
            Variant::VitH,
        ),
        (
            ModelSpec::vit_custom(768, 12, 12, vec![2, 5, 8]),
            Variant::VitCustom,
        ),
    ] {
        assert_eq!(s.variant, v);
    }
}

#[test]
fn bad_files_give_clear_errors() {
    let f = fx();
    let dir = tempfile::tempdir().unwrap();
    // Missing.
    let e = Checkpoint::open(&dir.path().join("nope.pth")).unwrap_err();
    assert!(matches!(e, SamError::NotFound(_)), "{e}");
    // Truncated safetensors.
    let bytes = std::fs::read(&f.mobile_path).unwrap();
    let p = dir.path().join("cut.safetensors");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = Checkpoint::open(&p).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    // Truncated .pth (the zip directory at the end is gone).
    let bytes = std::fs::read(&f.vit_path).unwrap();
    let p = dir.path().join("cut.pth");
    std::fs::write(&p, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = Checkpoint::open(&p).unwrap_err().to_string();
    assert!(e.contains("truncated or corrupt"), "{e}");
    // Not a checkpoint at all; legacy pickle.
    let p = dir.path().join("junk.pth");
    std::fs::write(&p, b"hello, this is not a model").unwrap();
    let e = Checkpoint::open(&p).unwrap_err().to_string();
    assert!(
        e.contains("neither a PyTorch zip checkpoint nor a safetensors"),
        "{e}"
    );
    std::fs::write(&p, [0x80u8, 0x02, b'}', b'.']).unwrap();
    let e = Checkpoint::open(&p).unwrap_err().to_string();
    assert!(e.contains("legacy"), "{e}");
    // Unknown layout.
    let p = dir.path().join("other.safetensors");
    let t = Tensor::zeros((2, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
    write_safetensors(&p, &[("encoder.weight".to_string(), t)]).unwrap();
    let e = Checkpoint::open(&p).unwrap_err();
    assert!(matches!(e, SamError::UnknownLayout { .. }), "{e}");
}

#[test]
fn wrong_or_missing_tensors_name_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let base = random_state_dict(&tiny_vit_spec(), 3).unwrap();
    // Wrong shape in the decoder.
    let mut v = base.clone();
    let i = v
        .iter()
        .position(|(n, _)| n == "mask_decoder.iou_token.weight")
        .unwrap();
    v[i].1 = Tensor::zeros((1, 128), candle_core::DType::F32, &Device::Cpu).unwrap();
    let p = dir.path().join("shape.safetensors");
    write_safetensors(&p, &v).unwrap();
    let e = SamModel::load(&p, DeviceChoice::Cpu).err().unwrap();
    let s = e.to_string();
    assert!(matches!(e, SamError::Mismatch { .. }), "{s}");
    assert!(
        s.contains("mask_decoder.iou_token.weight") && s.contains("shape"),
        "{s}"
    );
    // Missing tensor.
    let v: Vec<_> = base
        .iter()
        .filter(|(n, _)| n != "mask_decoder.output_upscaling.3.weight")
        .cloned()
        .collect();
    let p = dir.path().join("missing.pth");
    pth::write_state_dict(&p, &v).unwrap();
    let s = SamModel::load(&p, DeviceChoice::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(s.contains("mask_decoder.output_upscaling.3.weight"), "{s}");
    // Wrong block layout: a rel-pos table that is neither windowed nor global.
    let mut v = base.clone();
    let i = v
        .iter()
        .position(|(n, _)| n == "image_encoder.blocks.0.attn.rel_pos_h")
        .unwrap();
    v[i].1 = Tensor::zeros((30, 32), candle_core::DType::F32, &Device::Cpu).unwrap();
    let p = dir.path().join("relpos.safetensors");
    write_safetensors(&p, &v).unwrap();
    let s = Checkpoint::open(&p).unwrap_err().to_string();
    assert!(s.contains("rel_pos_h") && s.contains("30 rows"), "{s}");
}

#[test]
fn mobile_sam_end_to_end_is_deterministic() {
    let m = &fx().mobile;
    let (h, w) = (96, 128);
    let g = discs(h, w);
    let e1 = m.embed_grey(&g, h, w).unwrap();
    let e2 = m.embed_grey(&g, h, w).unwrap();
    assert_eq!(e1.dims(), &[1, 256, 64, 64]);
    assert_eq!(max_abs_diff(&e1, &e2), 0.0, "encoder not deterministic");
    assert!(max_abs(&e1).is_finite() && max_abs(&e1) > 0.0);
    let img = m.decoder.prepare(&e1).unwrap();
    let pts = [[100.0, 200.0], [700.5, 300.25], [512.0, 700.0]];
    let (m1, i1) = m.decoder.decode(&img, &pts).unwrap();
    let (m2, i2) = m.decoder.decode(&img, &pts).unwrap();
    assert_eq!(m1.dims(), &[3, 3, 256, 256]);
    assert_eq!(i1.dims(), &[3, 3]);
    assert_eq!(max_abs_diff(&m1, &m2), 0.0);
    assert_eq!(max_abs_diff(&i1, &i2), 0.0);
    // A prompt's answer does not depend on the other prompts of its batch.
    let (m3, i3) = m.decoder.decode(&img, &pts[1..2]).unwrap();
    let d = max_abs_diff(&m1.narrow(0, 1, 1).unwrap(), &m3);
    assert!(d <= 1e-4 * max_abs(&m3).max(1.0), "batch dependence {d}");
    assert!(max_abs_diff(&i1.narrow(0, 1, 1).unwrap(), &i3) <= 1e-4);
}

/// A 96 x 128 colour slice resized to 768 x 1024 (zero-padded to 1024 x 1024 by the
/// preprocessing, so window padding and image padding are both exercised), as RGB bytes.
fn test_rgb() -> (Vec<u8>, usize, usize) {
    let (h, w) = (96, 128);
    let (r, rh, rw) = resize_longest_side(&discs(h, w), h, w).unwrap();
    let rgb = r
        .iter()
        .flat_map(|&v| [v, v.saturating_add(7), v / 2])
        .collect();
    (rgb, rh, rw)
}

/// grainbreak's encoder of `m` against candle-transformers' on the same weights and image:
/// equal to float rounding (bound 1e-4 of the largest value). Returns grainbreak's embedding.
fn encoder_matches_candle(m: &SamModel, name: &str, rgb: &[u8], rh: usize, rw: usize) -> Tensor {
    let ours = m.embed_resized_rgb(rgb, rh, rw).unwrap();
    let theirs = m.embed_resized_rgb_candle(rgb, rh, rw).unwrap();
    assert_eq!(ours.dims(), theirs.dims());
    let scale = max_abs(&theirs);
    let d = max_abs_diff(&ours, &theirs);
    eprintln!("{name}: max |diff| {d:e}, max |candle| {scale}");
    assert!(scale > 0.1 && scale.is_finite());
    assert!(
        d <= 1e-4 * scale,
        "{name}: embeddings differ by {d} (scale {scale})"
    );
    ours
}

/// grainbreak's CPU TinyViT (fused passes, folded batch norms) against candle-transformers'
/// TinyViT on the same random MobileSAM weights.
#[test]
fn cpu_tinyvit_matches_candle_encoder() {
    let m = &fx().mobile;
    assert!(m.uses_cpu_tinyvit());
    assert!(!fx().vit.uses_cpu_tinyvit());
    let (rgb, rh, rw) = test_rgb();
    encoder_matches_candle(m, "TinyViT", &rgb, rh, rw);
}

/// grainbreak's CPU ViT (candle's layers, its own attention core with the decomposed
/// relative positions) against candle-transformers' `ImageEncoderViT` on the same random
/// weights: a small ViT with one windowed (14 x 14, padded 64 -> 70) and one global block.
/// Also bit-identical with 1 and 3 rayon threads.
#[test]
fn cpu_vit_matches_candle_encoder() {
    let m = &fx().vit;
    assert!(m.uses_cpu_vit() && !fx().mobile.uses_cpu_vit());
    let (rgb, rh, rw) = test_rgb();
    let ours = encoder_matches_candle(m, "ViT", &rgb, rh, rw);
    for n in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        let b = pool.install(|| m.embed_resized_rgb(&rgb, rh, rw).unwrap());
        assert_eq!(max_abs_diff(&ours, &b), 0.0, "{n} threads");
    }
}

/// The CPU TinyViT's chunks and windows are fixed by the network, not by the thread count:
/// bit-identical embeddings with 1, 3 and the default number of rayon threads.
#[test]
fn cpu_tinyvit_is_independent_of_the_thread_count() {
    let m = &fx().mobile;
    let (h, w) = (64, 48);
    let g = discs(h, w);
    let a = m.embed_grey(&g, h, w).unwrap();
    for n in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        let b = pool.install(|| m.embed_grey(&g, h, w).unwrap());
        assert_eq!(max_abs_diff(&a, &b), 0.0, "{n} threads");
    }
}

/// grainbreak's decoder (shared first layer, transposed convolutions as GEMMs) against
/// candle-transformers' stock `forward_for_embeddings` on the same weights and embedding: equal
/// to float rounding with candle's tanh GELU; the reference's exact GELU moves the logits by a
/// little, not a lot.
#[test]
fn fast_decoder_matches_candle_stock_decoder() {
    for m in [&fx().mobile, &fx().vit] {
        let (h, w) = (80, 80);
        let emb = m.embed_grey(&discs(h, w), h, w).unwrap();
        let img = m.decoder.prepare(&emb).unwrap();
        let pts = [
            [300.0, 310.0],
            [800.0, 100.0],
            [10.0, 1000.0],
            [512.0, 512.0],
        ];
        // candle takes the points of one call as ONE prompt: one call per point.
        let (mut sms, mut sis) = (Vec::new(), Vec::new());
        for p in &pts {
            let (m1, i1) = m
                .stock()
                .forward_for_embeddings(
                    &emb,
                    1024,
                    1024,
                    &[(p[0] / 1024.0, p[1] / 1024.0, true)],
                    true,
                )
                .unwrap();
            sms.push(m1);
            sis.push(i1);
        }
        let sm = Tensor::cat(&sms, 0).unwrap();
        let si = Tensor::cat(&sis, 0).unwrap();
        let (fm, fi) = m.decoder.decode_gelu(&img, &pts, Gelu::Tanh).unwrap();
        assert_eq!(sm.dims(), fm.dims());
        let scale = max_abs(&sm).max(1.0);
        let d = max_abs_diff(&sm, &fm);
        eprintln!("fast vs stock decoder: max |mask difference| {d:.3e} (scale {scale:.3e})");
        assert!(d <= 1e-4 * scale, "masks differ by {d} (scale {scale})");
        let d = max_abs_diff(&si, &fi);
        assert!(d <= 1e-4 * max_abs(&si).max(1.0), "iou differs by {d}");
        // The fused CPU tail (layer norm, GELU, hypernetwork, pixel shuffle in plain loops)
        // against the same steps as tensor ops.
        for g in [Gelu::Tanh, Gelu::Erf] {
            let (a, _) = m.decoder.decode_with(&img, &pts, g, true).unwrap();
            let (t, _) = m.decoder.decode_with(&img, &pts, g, false).unwrap();
            let d = max_abs_diff(&a, &t);
            assert!(d <= 1e-4 * scale, "fused vs tensor tail ({g:?}): {d}");
        }
        let (em, _) = m.decoder.decode_gelu(&img, &pts, Gelu::Erf).unwrap();
        let d = max_abs_diff(&em, &fm);
        assert!(
            d > 0.0 && d < 0.1 * scale,
            "erf vs tanh GELU: {d} (scale {scale})"
        );
    }
}

fn amg_sum(s: &AmgStats) -> u64 {
    s.dropped_pred_iou
        + s.dropped_stability
        + s.dropped_crop_edge
        + s.dropped_nms
        + s.dropped_small_region_nms
        + s.kept
}

#[test]
fn amg_through_the_real_predictor() {
    let m = &fx().mobile;
    let (h, w) = (96, 128);
    let g = discs(h, w);
    let mut p = CandlePredictor::new(m, 5).unwrap();
    p.set_grey(&g, h, w).unwrap();
    // Filters off: every candidate reaches NMS.
    let o = AmgOptions {
        points_per_side: 4,
        points_per_batch: 7,
        pred_iou_thresh: 0.0,
        stability_score_thresh: 0.0,
        min_mask_region_area: 20,
        ..Default::default()
    };
    let (masks, st) = generate_masks(&mut p, h, w, &o).unwrap();
    assert_eq!(st.candidates, 48);
    assert_eq!(amg_sum(&st), 48, "{st:?}");
    assert_eq!(st.kept as usize, masks.len());
    assert!(!masks.is_empty());
    for r in &masks {
        assert_eq!(r.mask.len(), h * w);
        assert_eq!(r.area as usize, r.mask.iter().filter(|&&v| v).count());
    }
    // The same slice twice gives the same masks.
    let (again, st2) = generate_masks(&mut p, h, w, &o).unwrap();
    assert_eq!(st2.kept, st.kept);
    assert!(masks.iter().zip(&again).all(|(a, b)| a.mask == b.mask));
    // The reference thresholds: the counts still add up.
    let (_, st) = generate_masks(
        &mut p,
        h,
        w,
        &AmgOptions {
            points_per_side: 4,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(amg_sum(&st), 48, "{st:?}");
}

#[test]
fn volume_driver_is_independent_of_the_worker_count() {
    use grainbreak_sam::SamVolumeOptions;
    let m = &fx().vit;
    let (nz, h, w) = (3, 40, 48);
    let mut vol = Vec::with_capacity(nz * h * w);
    for _ in 0..nz {
        vol.extend(discs(h, w).iter().map(|&v| v as u16 * 10));
    }
    let mut o = SamVolumeOptions::default();
    o.amg.points_per_side = 3;
    o.amg.pred_iou_thresh = 0.0;
    o.amg.stability_score_thresh = 0.0;
    o.policy.max_area_fraction = 1.0;
    o.decode_batch = 4;
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let cb = |_: usize, total: usize| {
        assert_eq!(total, nz);
        calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    };
    let (l1, s1) =
        grainbreak_sam::segment_volume_sam(&vol, [nz, h, w], [1e-5; 3], m, &o, &cb).unwrap();
    assert_eq!(calls.load(std::sync::atomic::Ordering::SeqCst), nz);
    assert_eq!(l1.len(), nz * h * w);
    assert_eq!(s1.slices.len(), nz);
    assert_eq!(s1.amg_total.candidates, (nz * 27) as u64);
    assert_eq!(amg_sum(&s1.amg_total), s1.amg_total.candidates);
    assert_eq!(
        s1.policy_total.masks_in, s1.amg_total.kept,
        "every kept mask reaches the label policy"
    );
    assert_eq!(s1.stitch.sections_per_slice.len(), nz);
    assert_eq!(
        s1.stitch.n_sections,
        s1.slices.iter().map(|s| s.policy.labels_out).sum::<u64>()
    );
    let max = l1.iter().cloned().max().unwrap() as u64;
    assert_eq!(max, s1.n_grains);
    o.slice_workers = 2;
    let (l2, s2) =
        grainbreak_sam::segment_volume_sam(&vol, [nz, h, w], [1e-5; 3], m, &o, &|_, _| {}).unwrap();
    assert_eq!(l1, l2);
    assert_eq!(s1.n_grains, s2.n_grains);
    // Bad input: a wrong voxel count and a constant volume are errors, not panics.
    let e = grainbreak_sam::segment_volume_sam(&vol[1..], [nz, h, w], [1e-5; 3], m, &o, &|_, _| {});
    assert!(e.is_err());
    let flat = vec![5u16; nz * h * w];
    let e = grainbreak_sam::segment_volume_sam(&flat, [nz, h, w], [1e-5; 3], m, &o, &|_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no contrast"), "{e}");
}
