//! The report's 3D view: the data round-trips through the page's JSON, and in headless
//! Chromium (when installed) the WebGL canvas renders something other than background, the
//! page's own pixel count says so, and a screenshot of the page is not blank.

use base64::Engine;
use grainbreak_study::report::write_report;
use grainbreak_study::results::{GrainView, StudyResults};
use std::path::Path;

/// Two unit cubes (in mm) side by side, fragments 0 and 1; "after" moves the second one up.
fn two_cubes() -> GrainView {
    let b64 = |v: &[u8]| base64::engine::general_purpose::STANDARD.encode(v);
    let corner = |i: u8| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64];
    // Outward quads of a cube with corners indexed by bits (x, y, z).
    let quads: [[u8; 4]; 6] = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let step = 1e-3 / 20000.0;
    let (mut before, mut after) = (Vec::new(), Vec::new());
    for b in 0..2 {
        for i in 0..8u8 {
            let c = corner(i);
            let p0 = [c[0] + 1.2 * b as f64, c[1], c[2]];
            let p1 = [p0[0], p0[1], p0[2] + 0.5 * b as f64];
            for (dst, p) in [(&mut before, p0), (&mut after, p1)] {
                for x in p {
                    dst.extend_from_slice(&((x * 1e-3 / step).round() as u16).to_le_bytes());
                }
            }
        }
    }
    let loops: Vec<u8> = quads
        .iter()
        .flatten()
        .copied()
        .chain(quads.iter().flatten().copied())
        .collect();
    GrainView {
        label: 7,
        n_blocks: 2,
        origin_m: [0.0; 3],
        step_m: step,
        block_nverts: b64(&[8, 8]),
        block_nfaces: b64(&[6, 6]),
        loop_lens: b64(&[4; 12]),
        loops: b64(&loops),
        before: b64(&before),
        after: b64(&after),
        fragment: b64(&[0, 0, 1, 0]),
    }
}

fn report(dir: &Path) -> String {
    let r = StudyResults {
        views: vec![two_cubes()],
        ..Default::default()
    };
    write_report(&r, &[], "", dir).unwrap();
    std::fs::read_to_string(dir.join("report.html")).unwrap()
}

#[test]
fn view_section_carries_the_grain_and_the_viewer() {
    let d = tempfile::tempdir().unwrap();
    let html = report(d.path());
    assert!(html.contains("<h2 id=\"view3d\">"));
    assert!(html.contains("<option value=\"0\">label 7</option>"));
    // three.js and the controls are inlined; nothing is loaded from elsewhere.
    assert!(html.contains("THREE.OrbitControls"));
    assert!(!html.contains("<script src"));
    let json = html
        .split("const GB_VIEWS = ")
        .nth(1)
        .unwrap()
        .split(";\n")
        .next()
        .unwrap();
    let v: Vec<GrainView> = serde_json::from_str(json).unwrap();
    assert_eq!(v, vec![two_cubes()]);
    // No view, no section.
    let e = tempfile::tempdir().unwrap();
    write_report(&StudyResults::default(), &[], "", e.path()).unwrap();
    let html = std::fs::read_to_string(e.path().join("report.html")).unwrap();
    assert!(!html.contains("id=\"view3d\""));
}

fn chromium() -> Option<&'static Path> {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .map(Path::new)
        .find(|p| p.exists())
}

fn headless(chromium: &Path, profile: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(chromium);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        // WebGL on the CPU (SwiftShader): this machine has no GPU.
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--virtual-time-budget=8000",
        // Tall enough that the view, under the summary, is in the screenshot.
        "--window-size=1000,2600",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

#[test]
fn view_renders_in_headless_chromium() {
    let Some(chromium) = chromium() else {
        eprintln!(
            "note: chromium not installed (apt-get install -y chromium); 3D view check skipped"
        );
        return;
    };
    let d = tempfile::tempdir().unwrap();
    report(d.path());
    if let Some(keep) = std::env::var_os("GRAINBREAK_KEEP_REPORT") {
        std::fs::copy(d.path().join("report.html"), keep).unwrap();
    }
    let url = format!("file://{}", d.path().join("report.html").display());
    let profile = tempfile::tempdir().unwrap();
    let out = headless(chromium, profile.path())
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dom = String::from_utf8_lossy(&out.stdout);
    let n: i64 = dom
        .split("data-nonblank-pixels=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no pixel count in the DOM"));
    // Two cubes filling a good part of a 900 x 560 canvas.
    assert!(
        n > 20_000,
        "only {n} non-background pixels: the view did not render"
    );
    // A screenshot of the page: it holds the two fragments' colours (tab10 blue and orange,
    // lit), which nothing else on this page has.
    let shot = d.path().join("shot.png");
    let profile = tempfile::tempdir().unwrap();
    let out = headless(chromium, profile.path())
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&shot).unwrap().to_rgb8();
    let blueish = img
        .pixels()
        .filter(|p| p[2] > p[0].saturating_add(60))
        .count();
    let orangeish = img
        .pixels()
        .filter(|p| p[0] > p[2].saturating_add(80) && p[1] > p[2])
        .count();
    if let Some(keep) = std::env::var_os("GRAINBREAK_KEEP_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }
    assert!(
        blueish > 2000 && orangeish > 2000,
        "blue {blueish}, orange {orangeish} pixels"
    );
}
