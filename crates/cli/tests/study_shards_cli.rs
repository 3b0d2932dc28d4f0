//! A study run in shards (plan, shards in any order, merge) gives the files of one local run,
//! timings aside; a merge before every shard has run is refused, as is a shard of an
//! unplanned folder. The same through a single-node Slurm (`--slurm`) when one is running:
//! `eval "$(bench/cluster/slurm-local.sh start)"` sets SLURM_CONF (.ci/run does it).

use std::path::{Path, PathBuf};
use std::process::Command;

fn gb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
        .args(args)
        .output()
        .expect("run grainbreak")
}

fn ok(args: &[&str]) {
    let o = gb(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                v.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    v.sort();
    v
}

/// JSON without wall-clock timings and the resume bookkeeping (the only fields a sharded
/// run may change).
fn strip(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(o) => {
            o.retain(|k, _| {
                !(k.contains("seconds")
                    || k.ends_with("wall_s")
                    || k.ends_with("per_s")
                    || k == "timings_s"
                    || k == "n_resumed")
            });
            o.values_mut().for_each(strip);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
        _ => {}
    }
}

/// A CSV without its wall-time column.
fn csv_without_wall(text: &str) -> String {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let skip: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| h.ends_with("wall_s"))
        .map(|(i, _)| i)
        .collect();
    std::iter::once(text.lines().next().unwrap_or(""))
        .chain(lines)
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| !skip.contains(i))
                .map(|(_, c)| c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn sharded_study_equals_the_local_run() {
    let t = tempfile::tempdir().unwrap();
    let cfg = t.path().join("study.toml");
    std::fs::write(
        &cfg,
        "[input]\nphantom_shape = \"40x96x96\"\nphantom_grains = 12\nphantom_seed = 3\n\
         [select]\nd_min_mm = 0.0\nd_max_mm = 10.0\nmax_grains = 5\ndrop_border = false\n\
         [crush]\nn_blocks = 20\n",
    )
    .unwrap();
    let (local, sharded) = (t.path().join("local"), t.path().join("sharded"));
    let (c, l, s) = (
        cfg.to_str().unwrap(),
        local.to_str().unwrap(),
        sharded.to_str().unwrap(),
    );
    ok(&["study", c, "--out", l, "--quiet"]);

    // A shard of a folder that was never planned is refused with the way out.
    let o = gb(&["study", s, "--run-shard", "0", "--quiet"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--shards N"));

    ok(&["study", c, "--out", s, "--shards", "3", "--quiet"]);
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sharded.join("shards.json")).unwrap())
            .unwrap();
    assert_eq!(plan["n_shards"], 3);
    assert_eq!(plan["n_selected"], 5);
    ok(&["study", s, "--run-shard", "2", "--quiet"]);
    // Two of three shards done: the merge refuses and names what is missing.
    let o = gb(&["study", s, "--merge", "--quiet"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not crushed yet"), "{err}");
    assert!(!sharded.join("manifest.json").exists());
    ok(&["study", s, "--run-shard", "0", "--quiet"]);
    ok(&["study", s, "--run-shard", "1", "--quiet"]);
    // A shard run again keeps its grains (resumable): nothing is crushed twice.
    let o = gb(&["study", s, "--run-shard", "1", "--quiet"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("(2 kept"));
    ok(&["study", s, "--merge", "--quiet"]);

    assert_same_study(&local, &sharded);
}

/// Every file of the local study `local` is in `other` with the same content, timings and
/// resume bookkeeping aside (report.html, which prints the wall time, is not compared).
fn assert_same_study(local: &Path, sharded: &Path) {
    let lf = files(local);
    let sf: Vec<PathBuf> = files(sharded)
        .into_iter()
        .filter(|p| !p.starts_with("shards") && p != Path::new("shards.json"))
        .collect();
    assert_eq!(lf, sf, "the same files");
    let mut compared = 0;
    for f in &lf {
        let (a, b) = (
            std::fs::read(local.join(f)).unwrap(),
            std::fs::read(sharded.join(f)).unwrap(),
        );
        let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("");
        match ext {
            "json" => {
                let mut ja: serde_json::Value = serde_json::from_slice(&a).unwrap();
                let mut jb: serde_json::Value = serde_json::from_slice(&b).unwrap();
                strip(&mut ja);
                strip(&mut jb);
                assert_eq!(ja, jb, "{}", f.display());
            }
            "csv" => assert_eq!(
                csv_without_wall(&String::from_utf8_lossy(&a)),
                csv_without_wall(&String::from_utf8_lossy(&b)),
                "{}",
                f.display()
            ),
            // The report prints the wall time; figures, meshes and VTK files are bytes.
            "html" => continue,
            _ => assert!(a == b, "{} differs", f.display()),
        }
        compared += 1;
    }
    assert!(compared > 40, "{compared} files compared");
}
fn study_toml(dir: &Path, grains: usize, max_grains: usize) -> PathBuf {
    let cfg = dir.join("study.toml");
    std::fs::write(
        &cfg,
        format!(
            "[input]\nphantom_shape = \"48x128x128\"\nphantom_grains = {grains}\nphantom_seed = 4\n\
             [select]\nd_min_mm = 0.0\nd_max_mm = 10.0\nmax_grains = {max_grains}\ndrop_border = false\n\
             [crush]\nn_blocks = 20\n"
        ),
    )
    .unwrap();
    cfg
}

#[test]
fn slurm_study_equals_the_local_run() {
    let slurm_up = std::env::var_os("SLURM_CONF").is_some()
        && Command::new("sinfo")
            .args(["-h", "-o", "%a"])
            .output()
            .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("up"));
    if !slurm_up {
        eprintln!(
            "skipped: no Slurm running (start one with eval \"$(bench/cluster/slurm-local.sh start)\")"
        );
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let cfg = study_toml(t.path(), 16, 12);
    let (local, slurm) = (t.path().join("local"), t.path().join("slurm"));
    let (c, l, s) = (
        cfg.to_str().unwrap(),
        local.to_str().unwrap(),
        slurm.to_str().unwrap(),
    );
    ok(&["study", c, "--out", l, "--quiet"]);
    ok(&[
        "study",
        c,
        "--out",
        s,
        "--slurm",
        "--array-size",
        "4",
        "--quiet",
    ]);
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(slurm.join("shards.json")).unwrap()).unwrap();
    assert_eq!(plan["n_selected"], 12);
    assert_eq!(plan["n_shards"], 4);
    for k in 0..4 {
        assert!(slurm.join(format!("shards/done_{k}.json")).exists());
    }
    assert_same_study(&local, &slurm);
}
