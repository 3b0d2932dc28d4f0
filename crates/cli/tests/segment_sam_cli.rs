//! `grainbreak segment --method sam`: without the `sam` feature a clear error; with it, the
//! whole pipeline on a small volume and a random-weight checkpoint.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
}

#[cfg(not(feature = "sam"))]
#[test]
fn sam_without_the_feature_says_how_to_rebuild() {
    let dir = tempfile::tempdir().unwrap();
    let out = bin()
        .args([
            "segment",
            "in.tif",
            "--method",
            "sam",
            "--checkpoint",
            "x.pth",
            "--out",
        ])
        .arg(dir.path().join("out.tif"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features sam"), "{err}");
}

#[cfg(feature = "sam")]
#[test]
fn sam_segments_a_small_volume() {
    use grainbreak_volume::{read_volume, write_volume, AnyVolume, ReadOptions, Volume};
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("tiny.pth");
    let sd = grainbreak_sam::random::random_state_dict(&grainbreak_sam::random::tiny_vit_spec(), 5)
        .unwrap();
    grainbreak_sam::pth::write_state_dict(&ck, &sd).unwrap();
    let (nz, h, w) = (2usize, 32usize, 40usize);
    let mut data = vec![100u16; nz * h * w];
    for z in 0..nz {
        for y in 8..24 {
            for x in 10..30 {
                data[(z * h + y) * w + x] = 2000;
            }
        }
    }
    let grey = dir.path().join("grey.tif");
    write_volume(
        &grey,
        &AnyVolume::U16(Volume::new([nz, h, w], [1e-5; 3], data).unwrap()),
    )
    .unwrap();
    let lab = dir.path().join("lab.tif");
    // No checkpoint: a clear error.
    let o = bin()
        .args(["segment", "--method", "sam", "--out"])
        .arg(&lab)
        .arg(&grey)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--checkpoint"));
    let o = bin()
        .args([
            "segment",
            "--method",
            "sam",
            "--points-per-side",
            "2",
            "--pred-iou-thresh",
            "0",
        ])
        .args([
            "--stability-thresh",
            "0",
            "--max-mask-fraction",
            "1",
            "--json",
            "--checkpoint",
        ])
        .arg(&ck)
        .arg("--out")
        .arg(&lab)
        .arg(&grey)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sam = &j["sam"];
    assert_eq!(sam["slices"].as_array().unwrap().len(), nz);
    assert_eq!(sam["amg_total"]["candidates"], 2 * 4 * 3);
    assert_eq!(
        sam["model"]
            .as_str()
            .unwrap()
            .split(' ')
            .take(2)
            .collect::<Vec<_>>(),
        ["custom", "ViT"]
    );
    let v = read_volume(&lab, &ReadOptions::default()).unwrap();
    let l = v.into_labels().unwrap();
    assert_eq!(l.shape(), [nz, h, w]);
    let max = l.data().iter().cloned().max().unwrap() as u64;
    assert_eq!(Some(max), j["n_grains"].as_u64());

    // Seed prompts: the classical pipeline finds the one box per slice, which gets 1 to 2
    // prompts at its distance maxima instead of the grid's 4.
    let seeded = |extra: &[&str]| {
        bin()
            .args(["segment", "--method", "sam", "--prompts", "seeds"])
            .args(["--seed-points-per-section", "2", "--pred-iou-thresh", "0"])
            .args([
                "--stability-thresh",
                "0",
                "--max-mask-fraction",
                "1",
                "--json",
            ])
            .args(extra)
            .arg("--checkpoint")
            .arg(&ck)
            .arg("--out")
            .arg(&lab)
            .arg(&grey)
            .output()
            .unwrap()
    };
    let o = seeded(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["prompts"], "seeds");
    let sl = j["sam"]["slices"].as_array().unwrap();
    let prompts: Vec<u64> = sl.iter().map(|s| s["prompts"].as_u64().unwrap()).collect();
    assert!(prompts.iter().all(|&p| (1..=2).contains(&p)), "{prompts:?}");
    let total: u64 = prompts.iter().sum();
    assert_eq!(j["sam"]["amg_total"]["candidates"], 3 * total);
    // Seed labels of the wrong shape, or without seed mode: clear errors.
    let bad = dir.path().join("bad.tif");
    write_volume(
        &bad,
        &AnyVolume::U32(Volume::new([1, h, w], [1e-5; 3], vec![1u32; h * w]).unwrap()),
    )
    .unwrap();
    let o = seeded(&["--seed-labels", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("shape"));
    let o = bin()
        .args(["segment", "--method", "sam", "--seed-labels"])
        .arg(&bad)
        .arg("--checkpoint")
        .arg(&ck)
        .arg("--out")
        .arg(&lab)
        .arg(&grey)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--prompts seeds"));
}
