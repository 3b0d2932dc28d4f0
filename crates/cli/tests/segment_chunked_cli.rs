//! `segment` chunk by chunk through the CLI (issue 19): a Zarr volume larger than
//! --memory-limit is segmented box by box into Zarr labels equal to the in-memory labels
//! (scored slab by slab: ARI >= 0.999, same count), measured grain by grain, and bad requests
//! are refused with a message.

use std::process::Command;

fn gb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args)
        .output()
        .expect("run grainbreak")
}

fn ok(args: &[&str]) -> (String, String) {
    let o = gb(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    (
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

fn fails(args: &[&str], word: &str) {
    let o = gb(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(err.contains(word), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s.lines().last().unwrap_or("")).expect("JSON line")
}

#[test]
fn a_zarr_volume_over_the_memory_limit_is_segmented_chunk_by_chunk_as_in_memory() {
    let t = tempfile::tempdir().unwrap();
    let p = |n: &str| t.path().join(n).to_str().unwrap().to_string();
    let (out, _) = ok(&[
        "phantom",
        "--spheres",
        "--shape",
        "64x160x160",
        "--sizes",
        "0.2mm:0.26mm",
        "--seed",
        "4",
        "--out",
        &p("ph"),
        "--json",
    ]);
    let n_truth = json(&out)["n_grains"].as_u64().unwrap();
    assert!(n_truth > 100, "{n_truth}");
    let grey = p("ph/grey.zarr");
    ok(&["segment", &grey, "--out", &p("mem.zarr")]);
    // 64 x 160 x 160 u16 needs about 22 MB in memory: a limit of 12 MB chunks it by itself.
    let (out, err) = ok(&[
        "--memory-limit",
        "12MB",
        "segment",
        &grey,
        "--out",
        &p("chunked.zarr"),
        "--json",
    ]);
    assert!(err.contains("chunk by chunk"), "{err}");
    let s = json(&out);
    let c = &s["chunked"];
    let grid: u64 = c["grid"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .product();
    assert!(grid >= 4, "{c}");
    assert!(c["chunk_bytes"].as_u64().unwrap() < 12_000_000, "{c}");
    // Chunked against in memory, and both against the truth, slab by slab.
    let (out, _) = ok(&[
        "score",
        &p("chunked.zarr"),
        &p("mem.zarr"),
        "--stream",
        "--json",
    ]);
    let agree = json(&out);
    assert_eq!(agree["n_pred"], agree["n_gt"], "{agree}");
    assert!(agree["ari"].as_f64().unwrap() >= 0.999, "{agree}");
    let (out, _) = ok(&[
        "score",
        &p("chunked.zarr"),
        &p("ph/labels.zarr"),
        "--stream",
        "--json",
    ]);
    let vs = json(&out);
    assert!(vs["frac_iou_gt_05"].as_f64().unwrap() >= 0.95, "{vs}");
    // Explicit cores and halo; the labels measure grain by grain.
    ok(&[
        "segment",
        &grey,
        "--out",
        &p("fixed.zarr"),
        "--chunk",
        "32x64x64",
        "--halo",
        "30",
    ]);
    let (out, _) = ok(&["score", &p("fixed.zarr"), &p("mem.zarr"), "--json"]);
    assert!(json(&out)["ari"].as_f64().unwrap() >= 0.999);
    let (_, _) = ok(&[
        "--memory-limit",
        "12MB",
        "measure",
        &p("chunked.zarr"),
        "--out",
        &p("grains.csv"),
        "--no-fd",
    ]);
    let rows = std::fs::read_to_string(p("grains.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows as u64, s["n_grains"].as_u64().unwrap());
    // Bad requests: a TIFF output of chunked Zarr, other methods, empty cores, tiny limits.
    fails(
        &[
            "--memory-limit",
            "12MB",
            "segment",
            &grey,
            "--out",
            &p("x.tif"),
        ],
        "Zarr",
    );
    fails(
        &[
            "segment",
            &grey,
            "--out",
            &p("x.zarr"),
            "--chunked",
            "--method",
            "components",
        ],
        "watershed",
    );
    fails(
        &[
            "segment",
            &grey,
            "--out",
            &p("x.zarr"),
            "--chunk",
            "0x64x64",
        ],
        "--chunk",
    );
    fails(
        &[
            "--memory-limit",
            "20KB",
            "segment",
            &grey,
            "--out",
            &p("x.zarr"),
            "--chunked",
        ],
        "memory-limit",
    );
    fails(
        &[
            "segment",
            &grey,
            "--out",
            &p("x.zarr"),
            "--chunked",
            "--normalize",
            "1:99",
        ],
        "normalisation",
    );
    // Nothing half-written is left behind by the failures.
    assert!(!t.path().join("x.zarr").exists());
    for e in std::fs::read_dir(t.path()).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.starts_with(".x.zarr"), "left behind: {name}");
    }
}

/// A chunked run killed midway (SIGKILL: no clean-up runs) leaves its finished chunks next to
/// the output; the same command again resumes from them and gives the labels an
/// uninterrupted run gives. Other parameters start afresh.
#[test]
fn a_killed_chunked_run_resumes_from_its_finished_chunks() {
    let t = tempfile::tempdir().unwrap();
    let p = |n: &str| t.path().join(n).to_str().unwrap().to_string();
    ok(&[
        "phantom",
        "--spheres",
        "--shape",
        "64x192x192",
        "--sizes",
        "0.2mm:0.26mm",
        "--seed",
        "6",
        "--out",
        &p("ph"),
    ]);
    let grey = p("ph/grey.zarr");
    let args = |out: &str| -> Vec<String> {
        [
            "segment", &grey, "--out", out, "--chunk", "16x32x32", "--halo", "28", "--json",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let (whole, _) = ok(&args(&p("whole.zarr"))
        .iter()
        .map(|s| s.as_str())
        .collect::<Vec<_>>());
    let whole = json(&whole);
    assert_eq!(whole["chunked"]["resumed_chunks"], 0);
    // 4 x 6 x 6 = 144 chunks: kill the run once a few are recorded.
    let journal = t.path().join(".run.zarr.resume");
    let mut child = Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args(&p("run.zarr")))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let recorded = || {
        std::fs::read_dir(&journal).map_or(0, |d| {
            d.filter(|e| {
                e.as_ref()
                    .is_ok_and(|e| e.file_name().to_string_lossy().starts_with("labels-"))
            })
            .count()
        })
    };
    while recorded() < 3 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be interrupted"
        );
        assert!(
            start.elapsed().as_secs() < 120,
            "no chunk recorded in 120 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !t.path().join("run.zarr").exists(),
        "a killed run left an output"
    );
    assert!(t.path().join(".run.zarr.partial").is_dir());
    let (out, err) = ok(&args(&p("run.zarr"))
        .iter()
        .map(|s| s.as_str())
        .collect::<Vec<_>>());
    assert!(err.contains("resuming"), "{err}");
    let s = json(&out);
    let resumed = s["chunked"]["resumed_chunks"].as_u64().unwrap();
    assert!((3..144).contains(&resumed), "{s}");
    assert_eq!(s["n_grains"], whole["n_grains"]);
    let (out, _) = ok(&["score", &p("run.zarr"), &p("whole.zarr"), "--json"]);
    let agree = json(&out);
    assert_eq!(agree["ari"].as_f64().unwrap(), 1.0, "{agree}");
    assert_eq!(agree["n_pred"], agree["n_gt"]);
    // Finished: no partial labels or records are left.
    assert!(!t.path().join(".run.zarr.partial").exists());
    assert!(!journal.exists());
}
