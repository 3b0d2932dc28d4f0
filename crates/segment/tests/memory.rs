//! Memory budget check on a large synthetic volume (the paper's 1400 x 1400 x 90 scan size).
//!
//! Ignored by default (about 2 GB and a minute or two on 2 cores). Run with
//! `cargo test -p grainbreak-segment --release --test memory -- --ignored --nocapture`;
//! `GRAINBREAK_MEM_SHAPE=1000x1000x1000` checks a 1000^3 volume (about 10 GB). The pipeline
//! runs as the CLI runs it: `solid` on the grey volume, the grey volume freed, then
//! `segment_solid`.
//! Reads the peak resident set (VmHWM) from /proc, so it runs on Linux only.

use grainbreak_segment::pipeline::{segment_solid, solid, SegmentParams};

fn vm_hwm_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
#[ignore]
fn big_volume_fits_the_documented_budget() {
    let shape: [usize; 3] = std::env::var("GRAINBREAK_MEM_SHAPE")
        .ok()
        .map(|s| {
            let v: Vec<usize> = s.split('x').map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .unwrap_or([90, 1400, 1400]);
    let [nz, ny, nx] = shape;
    let n = nz * ny * nx;
    // Simple cubic packing of touching balls of radius 20 voxels on a 38-voxel lattice (so
    // neighbours overlap slightly), grey 30000 in grains and 10000 in pores, plus a small
    // deterministic noise: solid fraction about 0.6, every grain touching six others.
    let r = 20.0f64;
    let a = 38.0f64;
    let grey: Vec<u16> = (0..n)
        .map(|i| {
            let z = (i / (ny * nx)) as f64;
            let y = ((i / nx) % ny) as f64;
            let x = (i % nx) as f64;
            let d = |c: f64| {
                let m = c.rem_euclid(a);
                m.min(a - m)
            };
            let dd = (d(z + 19.0).powi(2) + d(y + 19.0).powi(2) + d(x + 19.0).powi(2)).sqrt();
            let noise = ((i as u64).wrapping_mul(2654435761) % 2001) as i32 - 1000;
            ((if dd <= r { 30000 } else { 10000 }) + noise) as u16
        })
        .collect();
    let before = vm_hwm_bytes().unwrap_or(0);
    let t = std::time::Instant::now();
    let p = SegmentParams::default();
    let progress = |step: &str| {
        eprintln!(
            "  {step} (peak so far {:.2} GB)",
            vm_hwm_bytes().unwrap_or(0) as f64 / 1e9
        )
    };
    let (mask, s) = solid(&grey, shape, [1e-5; 3], &p, &progress).unwrap();
    drop(grey);
    let (labels, s) = segment_solid(mask, shape, [1e-5; 3], &p, s, &progress).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let peak = vm_hwm_bytes().unwrap_or(0);
    let per_voxel = peak as f64 / n as f64;
    eprintln!(
        "shape {shape:?}: {} grains, solid {:.3}, {secs:.1} s, peak RSS {:.2} GB ({per_voxel:.1} bytes/voxel incl. the u16 input (freed after thresholding) and the output labels; {:.2} GB before)",
        s.n_grains,
        s.solid_fraction,
        peak as f64 / 1e9,
        before as f64 / 1e9
    );
    for t in &s.timings {
        eprintln!("  {:<22} {:.2} s", t.step, t.seconds);
    }
    assert!(s.n_grains > 100);
    assert_eq!(labels.len(), n);
    // Documented budget: about 10 bytes/voxel (see the crate README), with some slack for
    // the flood queues and allocator overhead.
    assert!(
        per_voxel < 12.0,
        "{per_voxel} bytes/voxel exceeds the documented budget"
    );
    // 1000^3 at this rate must stay inside 24 GB.
    assert!(per_voxel * 1e9 < 24e9);
}
