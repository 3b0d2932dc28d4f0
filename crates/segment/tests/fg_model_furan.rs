//! Leave-one-slice-out check of the supervised foreground model on the real furan-sand CT
//! (`shared/data/furan-sand-ct`, skipped when absent): to score annotated slice k of the
//! 96 x 192 x 192 crop, train with the default bank and forest on the hand masks of the other
//! two annotated slices only, classify slice k and compare with its hand mask. The bar (issue
//! 3): above the author's Otsu masks on every slice. The classifier's own mask is scored here
//! (before the pipeline's 3D fill holes, which only adds enclosed pores; the README has both)
//! because classifying three planes costs a fraction of the whole crop.

use grainbreak_segment::features::Region;
use grainbreak_segment::pixel_classifier::{train, AnnotatedSlice, Annotation, TrainParams};
use grainbreak_volume::{read_volume, AnyVolume, ReadOptions};
use std::path::{Path, PathBuf};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/furan-sand-ct")
}

/// Plane of a 512 x 512 PNG mask cut to the crop (y, x = 160:352), as booleans.
fn crop_mask(path: &Path) -> Vec<bool> {
    let v = read_volume(path, &ReadOptions::default())
        .unwrap()
        .into_labels()
        .unwrap();
    assert_eq!(v.shape(), [1, 512, 512], "{}", path.display());
    let d = v.data();
    let mut out = Vec::with_capacity(192 * 192);
    for y in 160..352 {
        out.extend(d[y * 512 + 160..y * 512 + 352].iter().map(|&m| m != 0));
    }
    out
}

fn accuracy(a: &[bool], b: &[bool]) -> f64 {
    a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
}

#[test]
fn leave_one_slice_out_beats_the_authors_otsu_on_every_slice() {
    let dir = data_dir();
    let crop = dir.join("crop_gray_z0-96_y160-352_x160-352.tif");
    if !crop.exists() {
        eprintln!("skipped: {} not present", crop.display());
        return;
    }
    let AnyVolume::U8(grey) = read_volume(&crop, &ReadOptions::default()).unwrap() else {
        panic!("the crop is u8");
    };
    let shape = grey.shape();
    assert_eq!(shape, [96, 192, 192]);
    let spacing = grey.spacing_m();
    let gt: Vec<Vec<bool>> = (1..=3)
        .map(|k| crop_mask(&dir.join(format!("full_slices/masks_gt_CT00{k}.png"))))
        .collect();
    let otsu: Vec<f64> = (1..=3)
        .map(|k| {
            let o = crop_mask(&dir.join(format!("full_slices/masks_otsu_CT00{k}.png")));
            accuracy(&o, &gt[k - 1])
        })
        .collect();
    // The bar as measured by bench/segment/furan.sh on the author's Otsu crop.
    for (o, want) in otsu.iter().zip([0.9166, 0.9105, 0.9084]) {
        assert!((o - want).abs() < 1e-4, "author's Otsu {o} vs {want}");
    }
    let params = TrainParams::default();
    let mut got = Vec::new();
    for k in 0..3 {
        let slices: Vec<AnnotatedSlice> = (0..3)
            .filter(|&j| j != k)
            .map(|j| AnnotatedSlice {
                z: j,
                labels: gt[j]
                    .iter()
                    .map(|&g| {
                        if g {
                            Annotation::Grain
                        } else {
                            Annotation::Pore
                        }
                    })
                    .collect(),
            })
            .collect();
        let model = train(grey.data(), shape, spacing, &slices, &params).unwrap();
        let p = model
            .predict_proba_region(
                grey.data(),
                shape,
                spacing,
                Region {
                    start: [k, 0, 0],
                    end: [k + 1, 192, 192],
                },
            )
            .unwrap();
        let mask: Vec<bool> = p.iter().map(|&v| v > model.probability_threshold).collect();
        got.push(accuracy(&mask, &gt[k]));
    }
    eprintln!("leave-one-slice-out fg accuracy {got:?} vs the author's Otsu {otsu:?}");
    for k in 0..3 {
        assert!(
            got[k] > otsu[k],
            "slice {k}: classifier {} not above the author's Otsu {}",
            got[k],
            otsu[k]
        );
    }
}
