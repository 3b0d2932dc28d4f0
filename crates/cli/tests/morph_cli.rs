//! End-to-end tests of `grainbreak measure` and `grainbreak fractal`.

use grainbreak_volume::{write_labels, write_volume, AnyVolume, Volume};
use std::path::Path;
use std::process::Command;

mod common;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grainbreak"))
}

/// A 40 x 60 x 60 label volume: a ball (r = 10, label 3) and a 24:12:6 box (label 8),
/// voxel size 20 um.
fn two_grains(dir: &Path) -> std::path::PathBuf {
    let shape = [40, 60, 60];
    let mut l = vec![0u32; 40 * 60 * 60];
    for z in 0..40 {
        for y in 0..60 {
            for x in 0..60 {
                let d2 = (x as f64 - 18.0).powi(2)
                    + (y as f64 - 18.0).powi(2)
                    + (z as f64 - 20.0).powi(2);
                if d2 <= 100.0 {
                    l[(z * 60 + y) * 60 + x] = 3;
                }
                if (30..54).contains(&x) && (40..52).contains(&y) && (10..16).contains(&z) {
                    l[(z * 60 + y) * 60 + x] = 8;
                }
            }
        }
    }
    let p = dir.join("labels.tif");
    write_labels(&p, &Volume::new(shape, [20e-6; 3], l).unwrap()).unwrap();
    p
}

#[test]
fn measure_label_volume_csv_json_and_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let labels = two_grains(dir.path());
    let out = dir.path().join("particles.csv");
    let meshes = dir.path().join("meshes");
    let o = bin()
        .args([
            "measure",
            labels.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--meshes",
            meshes.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    let j: serde_json::Value =
        serde_json::from_str(stdout.trim()).expect("exactly one JSON object");
    assert_eq!(j["n_grains"], 2);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with(
        "label,n_voxels,volume_m3,mesh_volume_m3,area_m2,d_eq_m,a_m,b_m,c_m,ei,fi,si,convexity,fd,fd_r2,touches_border"
    ));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0][0], "3");
    assert_eq!(rows[1][0], "8");
    let f = |r: &Vec<&str>, i: usize| r[i].parse::<f64>().unwrap();
    // Box: 24 x 12 x 6 voxels of 20 um -> 1728 voxels, extents ~0.48/0.24/0.12 mm.
    assert_eq!(rows[1][1], "1728");
    assert!((f(&rows[1], 2) - 1728.0 * 8e-15).abs() < 1e-18);
    assert!((f(&rows[1], 9) - 0.5).abs() < 0.03, "EI {}", rows[1][9]);
    assert!((f(&rows[1], 10) - 0.5).abs() < 0.05, "FI {}", rows[1][10]);
    // Ball: smoothed SI close to 1, d_eq ~ 0.4 mm.
    assert!(f(&rows[0], 11) > 0.97, "SI {}", rows[0][11]);
    assert!((f(&rows[0], 5) / 0.4e-3 - 1.0).abs() < 0.02);
    assert_eq!(rows[0][15], "false");
    for l in [3, 8] {
        let m = grainbreak_morph::read_closed_mesh(meshes.join(format!("grain_{l}.stl"))).unwrap();
        assert!(m.signed_volume() > 0.0);
    }
    // Human output says its units.
    let o = bin()
        .args([
            "measure",
            labels.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--smooth",
            "0",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("mm"));
}

#[test]
fn measure_mesh_and_reject_open_mesh() {
    let dir = tempfile::tempdir().unwrap();
    // A 2 x 1 x 0.5 mm box as STL in millimetres.
    let v = vec![
        [0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [2.0, 1.0, 0.0],
        [0.0, 0.0, 0.5],
        [2.0, 0.0, 0.5],
        [0.0, 1.0, 0.5],
        [2.0, 1.0, 0.5],
    ];
    let t = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    let p = dir.path().join("box.stl");
    grainbreak_morph::write_mesh(&p, &grainbreak_morph::TriMesh::new(v, t)).unwrap();
    let out = dir.path().join("m.csv");
    let o = bin()
        .args([
            "measure",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--mesh-unit",
            "1mm",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = &j["particles"][0];
    assert!((m["volume_m3"].as_f64().unwrap() - 1e-9).abs() < 1e-15);
    assert!((m["a_m"].as_f64().unwrap() - 2e-3).abs() < 1e-9);
    assert!((m["ei"].as_f64().unwrap() - 0.5).abs() < 1e-9);

    let open = Path::new("/work/shared/data/rock-blocks/STL/SP1A.stl");
    if !open.exists() {
        eprintln!(
            "skipping the open-mesh check: {} not present",
            open.display()
        );
        return;
    }
    let o = bin()
        .args([
            "measure",
            open.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not closed"), "{err}");
}

/// Two disjoint boxes in one STL (2 x 1 x 0.5 mm, and 1 x 1 x 1 mm 5 mm away): measured as
/// two grains with their own axes, not as one grain with EI 0.17.
#[test]
fn measure_mesh_with_two_bodies_measures_each() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.stl"), dir.path().join("b.stl"));
    common::box_stl(&a, [1.0, 0.5, 0.25], [1.0, 0.5, 0.25], false);
    common::box_stl(&b, [5.5, 0.5, 0.5], [0.5, 0.5, 0.5], false);
    let (ma, mb) = (
        grainbreak_morph::read_closed_mesh(&a).unwrap(),
        grainbreak_morph::read_closed_mesh(&b).unwrap(),
    );
    let n = ma.vertices.len() as u32;
    let v: Vec<[f64; 3]> = ma.vertices.iter().chain(&mb.vertices).copied().collect();
    let t: Vec<[u32; 3]> = ma
        .triangles
        .iter()
        .copied()
        .chain(mb.triangles.iter().map(|t| t.map(|k| k + n)))
        .collect();
    let p = dir.path().join("two.stl");
    grainbreak_morph::write_mesh(&p, &grainbreak_morph::TriMesh::new(v.clone(), t.clone()))
        .unwrap();
    let out = dir.path().join("m.csv");
    let o = bin()
        .args([
            "measure",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--mesh-unit", "1mm", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("2 disjoint bodies"));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ps = j["particles"].as_array().unwrap();
    assert_eq!(ps.len(), 2);
    assert!((ps[0]["volume_m3"].as_f64().unwrap() - 1e-9).abs() < 1e-15);
    assert!((ps[0]["ei"].as_f64().unwrap() - 0.5).abs() < 1e-9);
    assert!((ps[1]["volume_m3"].as_f64().unwrap() - 1e-9).abs() < 1e-15);
    assert!((ps[1]["ei"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    // The library's single-grain entry point refuses the pair with the reason.
    let e = grainbreak_morph::measure_mesh(
        &grainbreak_morph::TriMesh::new(v, t),
        &grainbreak_morph::MeasureOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("2 disjoint bodies"), "{e}");
}

fn menger(n: usize) -> Vec<u8> {
    (0..n * n * n)
        .map(|i| {
            let (mut a, mut b, mut c) = (i % n, i / n % n, i / (n * n));
            while a > 0 || b > 0 || c > 0 {
                if (a % 3 == 1) as u8 + (b % 3 == 1) as u8 + (c % 3 == 1) as u8 >= 2 {
                    return 0;
                }
                a /= 3;
                b /= 3;
                c /= 3;
            }
            1
        })
        .collect()
}

#[test]
fn fractal_menger_binary_and_labels() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("menger.tif");
    write_volume(
        &p,
        &AnyVolume::U8(Volume::new([81; 3], [1e-5; 3], menger(81)).unwrap()),
    )
    .unwrap();
    let o = bin()
        .args([
            "fractal",
            p.to_str().unwrap(),
            "--sizes",
            "1,3,9,27",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["input_kind"], "binary");
    let obj = &j["objects"][0];
    assert!((obj["fd"].as_f64().unwrap() - 20f64.ln() / 3f64.ln()).abs() < 1e-12);
    assert_eq!(obj["counts"], serde_json::json!([160000, 8000, 400, 20]));
    // Powers of two and the human-readable table.
    let o = bin()
        .args(["fractal", p.to_str().unwrap()])
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("F_D = 2.50"), "{s}");

    let labels = two_grains(dir.path());
    let o = bin()
        .args([
            "fractal",
            labels.to_str().unwrap(),
            "--json",
            "--fit-range",
            "1:4",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["input_kind"], "labels");
    assert_eq!(j["objects"].as_array().unwrap().len(), 2);
    assert_eq!(j["objects"][1]["label"], 8);
}

#[test]
fn fractal_bad_input_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.tif");
    write_volume(
        &p,
        &AnyVolume::F32(Volume::new([4; 3], [1e-5; 3], vec![0.5f32; 64]).unwrap()),
    )
    .unwrap();
    let o = bin()
        .args(["fractal", p.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("integer"));
    let m = dir.path().join("m.tif");
    write_volume(
        &m,
        &AnyVolume::U8(Volume::new([81; 3], [1e-5; 3], menger(81)).unwrap()),
    )
    .unwrap();
    for bad in [
        ["--sizes", "geom:0.5"],
        ["--fit-range", "9"],
        ["--offsets", "0"],
        ["--max-size", "x"],
    ] {
        let o = bin().arg("fractal").arg(&m).args(bad).output().unwrap();
        assert!(!o.status.success(), "{bad:?}");
        assert!(String::from_utf8_lossy(&o.stderr).starts_with("error:"));
    }
}
