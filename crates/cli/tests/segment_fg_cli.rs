//! `grainbreak fg-train` and `grainbreak segment --fg-model` end to end on a small synthetic
//! scan: two touching bright balls whose annotation includes a rim one voxel wider than the
//! half-way grey level (what a hand annotator who counts the blurred edge draws).

use grainbreak_volume::{write_labels, write_volume, AnyVolume, Volume};
use std::path::Path;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
}

fn ok_json(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().expect("run grainbreak");
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(String::from_utf8(out.stdout).unwrap().trim()).unwrap()
}

fn err_text(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run grainbreak");
    assert!(!out.status.success(), "expected a failure");
    let e = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!e.contains("panicked"), "panic instead of an error: {e}");
    e
}

/// Grey scan and the annotation (u32 labels: 1 = grain) of the same shape.
fn scene(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let shape = [16, 40, 56];
    let centres = [(8.0, 20.0, 18.0), (8.0, 20.0, 37.0)];
    let mut grey = Vec::new();
    let mut ann = Vec::new();
    for z in 0..shape[0] {
        for y in 0..shape[1] {
            for x in 0..shape[2] {
                let d = centres
                    .iter()
                    .map(|c: &(f64, f64, f64)| {
                        ((z as f64 - c.0).powi(2)
                            + (y as f64 - c.1).powi(2)
                            + (x as f64 - c.2).powi(2))
                        .sqrt()
                    })
                    .fold(f64::INFINITY, f64::min);
                let v = 60.0 + 120.0 / (1.0 + ((d - 9.0) / 0.8).exp());
                grey.push(v.round() as u8);
                ann.push((d <= 10.0) as u32);
            }
        }
    }
    let g = dir.join("grey.tif");
    let a = dir.join("ann.tif");
    write_volume(
        &g,
        &AnyVolume::U8(Volume::new(shape, [1e-5; 3], grey).unwrap()),
    )
    .unwrap();
    write_labels(&a, &Volume::new(shape, [1e-5; 3], ann).unwrap()).unwrap();
    (g, a)
}

#[test]
fn train_segment_and_bad_models() {
    let dir = tempfile::tempdir().unwrap();
    let (grey, ann) = scene(dir.path());
    let model = dir.path().join("model.json");
    let t = ok_json(
        bin()
            .arg("fg-train")
            .arg(&grey)
            .args(["--mask", &format!("5={}", ann.display())])
            .args(["--mask", &format!("11={}", ann.display())])
            .args(["--trees", "20", "--json", "--out"])
            .arg(&model),
    );
    assert_eq!(t["n_samples"], 2 * 40 * 56);
    assert_eq!(t["slices"], serde_json::json!([5, 11]));
    let labels = dir.path().join("labels.tif");
    let s = ok_json(
        bin()
            .arg("segment")
            .arg(&grey)
            .arg("--fg-model")
            .arg(&model)
            .arg("--json")
            .arg("--out")
            .arg(&labels),
    );
    assert_eq!(s["n_grains"], 2, "{s}");
    // Plane 8 (never trained on): the model follows the annotation, a threshold does not.
    let score = |extra: &[&str], lab: &Path| {
        ok_json(
            bin()
                .arg("score")
                .arg(lab)
                .arg(&ann)
                .args(["--slice", "8", "--json"])
                .args(extra),
        )["foreground_accuracy"]
            .as_f64()
            .unwrap()
    };
    let fg = score(&[], &labels);
    let otsu_lab = dir.path().join("otsu.tif");
    ok_json(
        bin()
            .arg("segment")
            .arg(&grey)
            .arg("--json")
            .arg("--out")
            .arg(&otsu_lab),
    );
    let otsu = score(&[], &otsu_lab);
    assert!(fg > 0.99, "model {fg}");
    assert!(otsu < 0.985 && fg > otsu, "model {fg} vs Otsu {otsu}");

    // Truncated, foreign and missing model files, and a mask of the wrong size.
    let bytes = std::fs::read(&model).unwrap();
    let cut = dir.path().join("cut.json");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let seg = |m: &Path| {
        err_text(
            bin()
                .arg("segment")
                .arg(&grey)
                .arg("--fg-model")
                .arg(m)
                .arg("--out")
                .arg(dir.path().join("x.tif")),
        )
    };
    assert!(seg(&cut).contains("truncated"), "{}", seg(&cut));
    let foreign = dir.path().join("foreign.json");
    std::fs::write(&foreign, b"{\"a\": 1}").unwrap();
    assert!(seg(&foreign).contains("not a grainbreak foreground model"));
    assert!(seg(&dir.path().join("none.json")).contains("none.json"));
    let small = dir.path().join("small.tif");
    write_labels(
        &small,
        &Volume::new([1, 8, 8], [1e-5; 3], vec![1u32; 64]).unwrap(),
    )
    .unwrap();
    let e = err_text(
        bin()
            .arg("fg-train")
            .arg(&grey)
            .args(["--mask", &format!("3={}", small.display())])
            .arg("--out")
            .arg(dir.path().join("m2.json")),
    );
    assert!(e.contains("8 x 8") && e.contains("--mask-crop"), "{e}");
    let e = err_text(
        bin()
            .arg("fg-train")
            .arg(&grey)
            .args(["--mask", "three=x.png", "--out"])
            .arg(dir.path().join("m3.json")),
    );
    assert!(e.contains("not a number"), "{e}");
}
