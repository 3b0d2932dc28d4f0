//! Figures and report on a synthetic but realistic study: 24 grains (20 selected, 19 crushed,
//! one failed) with Weibull-distributed strengths (m = 3.15, sigma_0 = 51.38 MPa, the paper's
//! simulation values), force–displacement curves with a sawtooth and a splitting drop, their
//! fragments, lab strengths and curves, a loading-rate sweep, the runner's regressions
//! (computed here with grainbreak-stats exactly as the runner does) and a rendering of a grain
//! of 3 x 3 x 2 cubes split into four fragments.
//!
//! Set `GRAINBREAK_KEEP_FIGURES=DIR` to keep the figures and report for inspection.

use std::path::{Path, PathBuf};

use grainbreak_stats::{Model, SurvivalEstimator, WeibullOptions};
use grainbreak_study::figures::{render_all, Figure};
use grainbreak_study::report::write_report;
use grainbreak_study::results::*;

/// splitmix64: a tiny deterministic generator, enough for test data.
struct Rng(u64);
impl Rng {
    fn u(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.u()
    }
    fn weibull(&mut self, m: f64, s0: f64) -> f64 {
        s0 * (-(1.0 - self.u()).ln()).powf(1.0 / m)
    }
}

fn morph(rng: &mut Rng, d_m: f64, fd: f64) -> Morphology {
    let ei = rng.range(0.6, 0.92);
    let fi = rng.range(0.55, 0.9);
    let v = std::f64::consts::PI / 6.0 * d_m.powi(3);
    let si = rng.range(0.78, 0.93);
    // a b c with a * b * c = d^3 and the chosen ratios.
    let a = d_m / (ei * ei * fi).powf(1.0 / 3.0);
    Morphology {
        volume_m3: v,
        area_m2: (36.0 * std::f64::consts::PI * v * v).powf(1.0 / 3.0) / si,
        d_eq_m: d_m,
        a_m: a,
        b_m: a * ei,
        c_m: a * ei * fi,
        ei,
        fi,
        si,
        convexity: rng.range(0.85, 0.97),
        fd,
        fd_r2: 0.998,
    }
}

/// A crushing curve: Hertz-like rise F ~ k delta^1.5 to the peak, a small asperity drop at
/// 40 % of the peak displacement, and the splitting drop to 8 % after the peak.
fn curve(peak_n: f64, delta_peak_m: f64, n: usize, name: String) -> Curve {
    let mut d = Vec::with_capacity(n);
    let mut f = Vec::with_capacity(n);
    let n_peak = (n as f64 * 0.8) as usize;
    for i in 0..n {
        let x = delta_peak_m * i as f64 / n_peak as f64;
        let mut y = peak_n * (x / delta_peak_m).powf(1.5);
        let t = x / delta_peak_m;
        if (0.4..0.45).contains(&t) {
            y *= 0.9;
        }
        if i > n_peak {
            y = peak_n * 0.08 * (1.0 - (i - n_peak) as f64 / (n - n_peak) as f64);
        }
        d.push(x);
        f.push(y);
    }
    Curve {
        displacement_m: d,
        force_n: f,
        peak_index: Some(n_peak),
        name,
    }
}

fn cube(o: [f64; 3], s: f64) -> Vec<Vec<[f64; 3]>> {
    let p = |i: usize| {
        [
            o[0] + s * (i & 1) as f64,
            o[1] + s * ((i >> 1) & 1) as f64,
            o[2] + s * ((i >> 2) & 1) as f64,
        ]
    };
    [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ]
    .iter()
    .map(|f| f.iter().map(|&i| p(i)).collect())
    .collect()
}

fn rendering() -> BreakageRendering {
    let s = 0.4e-3;
    let mut before = Vec::new();
    let mut after = Vec::new();
    let mut frag = Vec::new();
    for k in 0..2 {
        for j in 0..3 {
            for i in 0..3 {
                let o = [
                    i as f64 * s - 1.5 * s,
                    j as f64 * s - 1.5 * s,
                    k as f64 * s - s,
                ];
                before.push(cube(o, s));
                // Split by the planes x = 0 and y = 0 (between cubes 1 and 2): four fragments,
                // the corner cube (2, 2, 1) broken off as a single-block fine.
                let f = if (i, j, k) == (2, 2, 1) {
                    4
                } else {
                    (i >= 2) as usize + 2 * (j >= 2) as usize
                };
                let shift = [
                    if i >= 2 { 0.15e-3 } else { -0.05e-3 },
                    if j >= 2 { 0.15e-3 } else { -0.05e-3 },
                    if f == 4 { 0.3e-3 } else { 0.0 },
                ];
                after.push(cube([o[0] + shift[0], o[1] + shift[1], o[2] + shift[2]], s));
                frag.push(f);
            }
        }
    }
    BreakageRendering {
        label: 3,
        blocks_before: before,
        blocks_after: after,
        fragment_of_block: frag,
    }
}

fn fit(
    relation: &str,
    xname: &str,
    yname: &str,
    pts: &[(f64, f64)],
    models: &[Model],
) -> Vec<FitRecord> {
    let (x, y): (Vec<f64>, Vec<f64>) = pts.iter().copied().unzip();
    models
        .iter()
        .filter_map(|&m| grainbreak_stats::fit_model(m, &x, &y).ok())
        .map(|r| FitRecord {
            relation: relation.into(),
            x: xname.into(),
            y: yname.into(),
            model: r.model.name().into(),
            params: std::iter::once(r.a)
                .chain(std::iter::once(r.b))
                .chain(r.c)
                .collect(),
            r2: r.r2.unwrap_or(f64::NAN),
            mse: r.mse,
            n: r.n,
        })
        .collect()
}

fn weibull(source: &str, s: &[f64]) -> WeibullSummary {
    let opts = WeibullOptions {
        confidence: Some(0.9),
        ..WeibullOptions::default()
    };
    let w = grainbreak_stats::weibull_fit(s, &opts).unwrap();
    let (sorted, ps) =
        grainbreak_stats::survival_probabilities(s, SurvivalEstimator::Paper).unwrap();
    WeibullSummary {
        source: source.into(),
        m: w.m,
        sigma0_pa: w.sigma0,
        m_ci: w.m_ci.unwrap_or([f64::NAN; 2]),
        sigma0_ci_pa: w.sigma0_ci.unwrap_or([f64::NAN; 2]),
        n: w.n,
        method: w.method.name().into(),
        strengths_pa: sorted,
        survival: ps,
        estimator: SurvivalEstimator::Paper.name().into(),
    }
}

pub fn synthetic() -> StudyResults {
    let mut rng = Rng(7);
    let mut r = StudyResults {
        spacing_m: [22e-6; 3],
        ..Default::default()
    };
    for label in 1..=24u32 {
        let d = rng.range(1.2e-3, 1.9e-3);
        let fd = 2.78 - 0.06 * d * 1e3 + rng.range(-0.02, 0.02);
        let m = morph(&mut rng, d, fd);
        let selected = label <= 20;
        let mut g = GrainRecord {
            label,
            morphology: m.clone(),
            touches_border: label > 22,
            selected,
            crush: None,
            error: None,
        };
        if label == 7 {
            g.error = Some("DEM unstable at step 1234: non-finite block state".into());
        } else if selected {
            let sigma = rng.weibull(3.15, 51.38e6);
            let gap = m.c_m;
            let peak = sigma * gap * gap;
            let delta = 0.04 * gap;
            let n_primary = 2 + (label % 3) as usize;
            g.crush = Some(CrushOutcome {
                peak_force_n: peak,
                d_strength_m: gap,
                sigma_f_pa: sigma,
                n_blocks: 400,
                n_bonds: 2100,
                n_bonds_broken: 300 + label as usize,
                n_primary_fragments: n_primary,
                n_fragments: n_primary + 8,
                curve: curve(peak, delta, 900, format!("grain {label}")),
                wall_seconds: 12.5,
                kinetic_ratio: if label == 11 {
                    0.03
                } else {
                    1e-4 * label as f64
                },
            });
            for (id, k) in (0..n_primary + 8).enumerate() {
                let (nb, dd) = if k < n_primary {
                    (40 + 20 * k, rng.range(0.5e-3, 0.95e-3))
                } else if k < n_primary + 5 {
                    (2 + k % 3, rng.range(0.2e-3, 0.45e-3))
                } else {
                    (1, rng.range(0.1e-3, 0.2e-3))
                };
                let ffd = 2.2 + 0.5 * (-3.0 * dd * 1e3).exp() + rng.range(-0.03, 0.03);
                r.fragments.push(FragmentRecord {
                    parent_label: label,
                    fragment_id: id,
                    n_blocks: nb,
                    morphology: morph(&mut rng, dd, ffd),
                });
            }
        }
        r.grains.push(g);
    }
    let sim: Vec<f64> = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref().map(|c| c.sigma_f_pa))
        .collect();
    let lab: Vec<f64> = (0..30).map(|_| rng.weibull(2.21, 50.65e6)).collect();
    r.weibull = vec![weibull("simulation", &sim), weibull("lab", &lab)];
    // Fits as the runner makes them.
    let before: Vec<&Morphology> = r
        .grains
        .iter()
        .filter(|g| g.selected)
        .map(|g| &g.morphology)
        .collect();
    let after: Vec<&Morphology> = r
        .fragments
        .iter()
        .filter(|f| f.n_blocks >= 2)
        .map(|f| &f.morphology)
        .collect();
    let lin_exp = [Model::Linear, Model::Exp, Model::ExpLoglin];
    let pts = |ms: &[&Morphology], fx: fn(&Morphology) -> f64, fy: fn(&Morphology) -> f64| {
        ms.iter().map(|m| (fx(m), fy(m))).collect::<Vec<_>>()
    };
    let d_mm = |m: &Morphology| m.d_eq_m * 1e3;
    let fd = |m: &Morphology| m.fd;
    r.fits.extend(fit(
        "fd_vs_d_before",
        "d_mm",
        "fd",
        &pts(&before, d_mm, fd),
        &lin_exp,
    ));
    r.fits.extend(fit(
        "fd_vs_d_after",
        "d_mm",
        "fd",
        &pts(&after, d_mm, fd),
        &lin_exp,
    ));
    let sfd: Vec<(f64, f64)> = r
        .grains
        .iter()
        .filter_map(|g| {
            g.crush
                .as_ref()
                .map(|c| (g.morphology.fd, c.sigma_f_pa / 1e6))
        })
        .collect();
    r.fits
        .extend(fit("strength_vs_fd", "fd", "sigma_f_mpa", &sfd, &lin_exp));
    for (name, f) in [
        ("ei", (|m: &Morphology| m.ei) as fn(&Morphology) -> f64),
        ("fi", |m: &Morphology| m.fi),
        ("si", |m: &Morphology| m.si),
    ] {
        r.fits.extend(fit(
            &format!("{name}_vs_fd_before"),
            "fd",
            name,
            &pts(&before, fd, f),
            &[Model::Linear, Model::Exp],
        ));
        r.fits.extend(fit(
            &format!("{name}_vs_fd_after"),
            "fd",
            name,
            &pts(&after, fd, f),
            &[Model::Linear, Model::Exp],
        ));
    }
    r.lab_curves = (0..4)
        .map(|i| {
            let mut c = curve(
                60.0 + 25.0 * i as f64,
                0.05e-3 + 0.01e-3 * i as f64,
                400,
                format!("lab test {}", i + 1),
            );
            c.peak_index = c.peak_index.map(|p| p - i);
            c
        })
        .collect();
    r.rate_sweep = [0.5, 0.2, 0.1, 0.04, 0.01]
        .iter()
        .map(|&v| {
            (
                v,
                curve(80.0 * (1.0 + 0.3 * v), 0.05e-3, 600, format!("v = {v} m/s")),
            )
        })
        .collect();
    r.rendering = Some(rendering());
    r
}

const ALL_IDS: [&str; 10] = [
    "fig05_loading_rates",
    "fig09b_force_displacement",
    "fig06_lab_force_displacement",
    "fig08_strength_survival",
    "fig10_breakage_rendering",
    "fig11_size_histograms",
    "fig12_fd_vs_size",
    "fig13_strength_vs_fd",
    "fig14_shape_vs_fd_before",
    "fig15_shape_vs_fd_after",
];

fn out_dir(name: &str) -> (Option<tempfile::TempDir>, PathBuf) {
    match std::env::var_os("GRAINBREAK_KEEP_FIGURES") {
        Some(d) => {
            let p = PathBuf::from(d).join(name);
            std::fs::create_dir_all(&p).unwrap();
            (None, p)
        }
        None => {
            let t = tempfile::tempdir().unwrap();
            let p = t.path().to_path_buf();
            (Some(t), p)
        }
    }
}

/// The `width`/`height` attributes of an SVG's root element.
fn svg_size(doc: &roxmltree::Document) -> (u32, u32) {
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    let num = |a: &str| {
        root.attribute(a)
            .unwrap()
            .trim_end_matches("px")
            .parse::<u32>()
            .unwrap()
    };
    (num("width"), num("height"))
}

fn svg_texts(doc: &roxmltree::Document) -> Vec<String> {
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| n.descendants().filter_map(|c| c.text()).collect::<String>())
        .collect()
}

#[test]
fn every_figure_is_written_and_readable() {
    let r = synthetic();
    let (_keep, dir) = out_dir("figures");
    let figs = render_all(&r, &dir).unwrap();
    let ids: Vec<&str> = figs.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(ids, ALL_IDS);
    let expect_labels: &[(&str, &[&str])] = &[
        (
            "fig05_loading_rates",
            &[
                "Displacement (mm)",
                "Force (N)",
                "v = 0.5 m/s",
                "detected splitting peak",
            ],
        ),
        (
            "fig09b_force_displacement",
            &["Displacement (mm)", "Force (N)", "grain "],
        ),
        (
            "fig06_lab_force_displacement",
            &["Displacement (mm)", "Force (N)", "lab test 1"],
        ),
        (
            "fig08_strength_survival",
            &[
                "Crushing strength σ",
                "Probability of survival P",
                "Grain / test number",
                "Weibull: m = ",
            ],
        ),
        (
            "fig10_breakage_rendering",
            &[
                "(a) before breakage: 18 blocks",
                "(b) after breakage: 5 fragments",
                "mm",
            ],
        ),
        (
            "fig11_size_histograms",
            &[
                "Particle size d (mm)",
                "Number of particles",
                "(a) before breakage",
                "(b) after breakage",
            ],
        ),
        (
            "fig12_fd_vs_size",
            &[
                "Particle size d (mm)",
                "3D fractal dimension F",
                "linear: R² = ",
            ],
        ),
        (
            "fig13_strength_vs_fd",
            &["3D fractal dimension F", "Crushing strength σ", "MPa²"],
        ),
        (
            "fig14_shape_vs_fd_before",
            &[
                "Elongation index EI = b/a",
                "Flatness index FI = c/b",
                "Sphericity index SI",
            ],
        ),
        (
            "fig15_shape_vs_fd_after",
            &["Elongation index EI = b/a", "fragments (n = "],
        ),
    ];
    for f in &figs {
        assert!(f.png.is_file() && f.svg.is_file(), "{}", f.id);
        assert_eq!(f.png, dir.join(format!("{}.png", f.id)));
        let img = image::open(&f.png).unwrap().to_rgb8();
        let svg = std::fs::read_to_string(&f.svg).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{}: {e}", f.id));
        assert_eq!(img.dimensions(), svg_size(&doc), "{}", f.id);
        assert!(img.width() >= 1000 && img.height() >= 700, "{}", f.id);
        // Not blank: a real drawing has many non-white pixels and dark (text/axis) pixels.
        let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 80)).count();
        let n = (img.width() * img.height()) as usize;
        assert!(
            non_white > n / 100,
            "{}: {non_white} non-white of {n}",
            f.id
        );
        assert!(dark > 2000, "{}: {dark} dark pixels", f.id);
        let texts = svg_texts(&doc).join("\n");
        let (_, want) = expect_labels.iter().find(|(id, _)| *id == f.id).unwrap();
        for w in *want {
            assert!(texts.contains(w), "{}: no text '{w}' in\n{texts}", f.id);
        }
        assert!(!f.caption.is_empty() && !f.title.is_empty());
    }
    // The strength figure's legend carries the fitted modulus of each data set.
    let fig8 = std::fs::read_to_string(dir.join("fig08_strength_survival.svg")).unwrap();
    for w in &r.weibull {
        assert!(
            fig8.contains(&format!("m = {:.2}", w.m)),
            "m of {} missing",
            w.source
        );
    }
    // No temporary files left behind.
    for e in std::fs::read_dir(&dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.ends_with(".tmp"), "{name}");
    }
}

#[test]
fn figures_without_data_are_skipped() {
    let mut r = synthetic();
    r.lab_curves.clear();
    r.rate_sweep.clear();
    r.rendering = None;
    r.weibull.retain(|w| w.source == "simulation");
    let dir = tempfile::tempdir().unwrap();
    let figs = render_all(&r, dir.path()).unwrap();
    let ids: Vec<&str> = figs.iter().map(|f| f.id.as_str()).collect();
    for gone in [
        "fig05_loading_rates",
        "fig06_lab_force_displacement",
        "fig10_breakage_rendering",
    ] {
        assert!(!ids.contains(&gone));
        assert!(!dir.path().join(format!("{gone}.png")).exists());
        assert!(!dir.path().join(format!("{gone}.svg")).exists());
    }
    assert_eq!(figs.len(), 7);
    let svg = std::fs::read_to_string(dir.path().join("fig08_strength_survival.svg")).unwrap();
    assert!(svg.contains("simulation") && !svg.contains("lab ("));

    // An empty study has nothing to draw.
    let empty = tempfile::tempdir().unwrap();
    assert!(render_all(&StudyResults::default(), empty.path())
        .unwrap()
        .is_empty());
    assert_eq!(std::fs::read_dir(empty.path()).unwrap().count(), 0);
}

#[test]
fn bad_data_is_an_error_naming_the_figure() {
    let mut r = synthetic();
    r.grains[0].crush.as_mut().unwrap().curve.peak_index = Some(10_000);
    let dir = tempfile::tempdir().unwrap();
    // The curve of the weakest or strongest grain is always drawn; make every curve bad.
    for g in &mut r.grains {
        if let Some(c) = g.crush.as_mut() {
            c.curve.peak_index = Some(10_000);
        }
    }
    let e = render_all(&r, dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("fig09b_force_displacement") && e.contains("peak index"),
        "{e}"
    );

    let mut r = synthetic();
    r.rendering.as_mut().unwrap().fragment_of_block.pop();
    let e = render_all(&r, dir.path()).unwrap_err().to_string();
    assert!(e.contains("fig10") && e.contains("must match"), "{e}");
}

#[test]
fn figures_are_deterministic() {
    let r = synthetic();
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let fa = render_all(&r, a.path()).unwrap();
    let fb = render_all(&r, b.path()).unwrap();
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(
            std::fs::read(&x.png).unwrap(),
            std::fs::read(&y.png).unwrap(),
            "{}",
            x.id
        );
        assert_eq!(
            std::fs::read(&x.svg).unwrap(),
            std::fs::read(&y.svg).unwrap(),
            "{}",
            x.id
        );
        assert_eq!(x.caption, y.caption);
    }
}

fn report_for(
    name: &str,
) -> (
    Option<tempfile::TempDir>,
    PathBuf,
    StudyResults,
    Vec<Figure>,
) {
    let r = synthetic();
    let (keep, dir) = out_dir(name);
    let figs = render_all(&r, &dir.join("figures")).unwrap();
    write_report(
        &r,
        &figs,
        "[input]\nvolume = \"scan.tif\" # <scan & more>\n",
        &dir,
    )
    .unwrap();
    (keep, dir, r, figs)
}

#[test]
fn report_holds_every_figure_and_the_numbers() {
    let (_keep, dir, r, figs) = report_for("report");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    // Self-contained: no external resource of any kind.
    for bad in [
        "http://",
        "https://",
        "src=\"figures/",
        "<link",
        "<script src",
    ] {
        assert!(!html.contains(bad), "report references '{bad}'");
    }
    assert_eq!(html.matches("<img ").count(), figs.len());
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        figs.len()
    );
    for f in &figs {
        assert!(html.contains(&format!("id=\"{}\"", f.id)), "{}", f.id);
        assert!(
            html.contains(&grainbreak_study::report::rich_html(&f.caption)),
            "caption of {}",
            f.id
        );
    }
    // Configuration, escaped.
    assert!(html.contains("volume = &quot;scan.tif&quot; # &lt;scan &amp; more&gt;"));
    // Weibull numbers with their intervals.
    for w in &r.weibull {
        assert!(html.contains(&format!("{:.3}", w.m)), "m of {}", w.source);
        assert!(
            html.contains(&format!("{:.2}", w.sigma0_pa / 1e6)),
            "sigma0 of {}",
            w.source
        );
        assert!(html.contains(&format!("{:.2}", w.sigma0_ci_pa[0] / 1e6)));
    }
    // Every fit with R^2 and MSE.
    for f in &r.fits {
        assert!(
            html.contains(&format!("{:.4}", f.r2)),
            "r2 of {} {}",
            f.relation,
            f.model
        );
    }
    // Counts, the failure and the quasi-static flag.
    assert!(html.contains("DEM unstable at step 1234"));
    assert!(
        html.contains("grains crushed</th><td>19</td>"),
        "crushed count"
    );
    assert!(html.contains("failed</th><td>1</td>"));
    assert!(
        html.contains("class=\"warn\""),
        "grain 11's kinetic ratio 0.03 is flagged"
    );
    // Mean shape indexes of the selected grains.
    let sel: Vec<&GrainRecord> = r.grains.iter().filter(|g| g.selected).collect();
    let mean_ei = sel.iter().map(|g| g.morphology.ei).sum::<f64>() / sel.len() as f64;
    assert!(html.contains(&format!("{mean_ei:.3}")));

    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(js["n_grains"], 24);
    assert_eq!(js["n_selected"], 20);
    assert_eq!(js["n_crushed"], 19);
    assert_eq!(js["n_failed"], 1);
    assert_eq!(js["n_fragments"], r.fragments.len());
    assert_eq!(js["weibull"].as_array().unwrap().len(), 2);
    let w0 = &js["weibull"][0];
    assert_eq!(w0["source"], "simulation");
    assert!((w0["m"].as_f64().unwrap() - r.weibull[0].m).abs() < 1e-12);
    assert!((w0["sigma0_mpa"].as_f64().unwrap() - r.weibull[0].sigma0_pa / 1e6).abs() < 1e-9);
    assert_eq!(js["fits"].as_array().unwrap().len(), r.fits.len());
    let list = js["figures"].as_array().unwrap();
    assert_eq!(list.len(), figs.len());
    for (j, f) in list.iter().zip(&figs) {
        assert_eq!(j["id"], f.id.as_str());
        // Paths relative to the study folder, so the folder can be moved.
        assert_eq!(j["png"], format!("figures/{}.png", f.id));
        assert!(dir.join(j["svg"].as_str().unwrap()).is_file());
    }
}

/// The report's text as a reader sees it: without the `<script>`, `<style>` and `<pre>`
/// (the configuration as run) elements and without `<code>` (column and relation names as the
/// CSV files spell them), tags and their attributes removed.
fn visible_prose(html: &str) -> String {
    let mut h = html.to_string();
    for tag in ["script", "style", "pre", "code"] {
        let (open, close) = (format!("<{tag}>"), format!("</{tag}>"));
        while let Some(i) = h.find(&open) {
            let j = h[i..].find(&close).expect("closed element") + i + close.len();
            h.replace_range(i..j, " ");
        }
    }
    let mut text = String::with_capacity(h.len());
    let mut in_tag = false;
    for c in h.chars() {
        match c {
            '<' => in_tag = true,
            '>' => in_tag = false,
            _ if !in_tag => text.push(c),
            _ => {}
        }
    }
    text
}

#[test]
fn report_symbols_have_real_subscripts() {
    let (_keep, dir, _r, figs) = report_for("report_subscripts");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    // Table headers and summary rows.
    for th in [
        "<th>F<sub>D</sub></th>",
        "<th>σ<sub>f</sub> (MPa)</th>",
        "<th>P<sub>s</sub> estimator</th>",
        "<th>σ<sub>0</sub> (MPa)</th>",
        "<th>peak force F<sub>f</sub></th>",
        "<th>strength σ<sub>f</sub></th>",
    ] {
        assert!(html.contains(th), "{th}");
    }
    // Notes and captions: the figures' `σ_f = F_f / d²` and `F_D` pass through as <sub>.
    let fig13 = figs
        .iter()
        .find(|f| f.id == "fig13_strength_vs_fd")
        .unwrap();
    assert!(fig13.caption.contains("σ_f = F_f / d²") && fig13.caption.contains("F_D"));
    assert!(html.contains("σ<sub>f</sub> = F<sub>f</sub> / d²"));
    assert!(html.contains("P<sub>s</sub> = exp(−(σ/σ<sub>0</sub>)<sup>m</sup>)"));
    // Nothing a reader sees spells a symbol with an underscore or a Unicode subscript.
    let prose = visible_prose(&html);
    assert!(
        prose.contains("Jaeger crushing strength σf = Ff / d²"),
        "tags stripped"
    );
    for bad in [
        "sigma_f", "sigma_0", "sigma0", "F_D", "F_f", "P_s", "σ_f", "σ₀", "_{",
    ] {
        if let Some(i) = prose.find(bad) {
            let ctx: String = prose[i.saturating_sub(80)..].chars().take(160).collect();
            panic!("'{bad}' in the report's text: ...{ctx}...");
        }
    }
    // Column and relation names stay as the CSV files spell them, marked as code.
    assert!(html.contains("<td><code>sigma_f_mpa</code></td>"));
    assert!(html.contains("<td><code>fd_vs_d_before</code></td>"));
    assert!(html.contains("(<code>d_mm</code> in mm, <code>sigma_f_mpa</code> in MPa)"));
}

/// Loads report.html in headless Chromium and reads back, through the page title set by an
/// inline script after load, how many images decoded (naturalWidth > 0) out of how many.
#[test]
fn report_renders_in_headless_chromium() {
    let chromium = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .map(Path::new)
        .find(|p| p.exists());
    let Some(chromium) = chromium else {
        eprintln!("note: chromium not installed (apt-get install -y chromium); headless report check skipped");
        return;
    };
    let (_keep, dir, _r, figs) = report_for("report_chromium");
    let profile = tempfile::tempdir().unwrap();
    let url = format!("file://{}", dir.join("report.html").display());
    let out = std::process::Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--virtual-time-budget=5000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let title = dom
        .split("<title>")
        .nth(1)
        .and_then(|t| t.split("</title>").next())
        .unwrap_or_else(|| panic!("no title in the DOM: {}", &dom[..dom.len().min(500)]));
    let want = format!("images decoded: {} of {}", figs.len(), figs.len());
    assert!(title.contains(&want), "title '{title}', want '{want}'");
}

/// Every `<text>` element of an SVG with its attributes, in document order.
fn svg_text_nodes(svg: &str) -> Vec<(String, std::collections::HashMap<String, String>)> {
    let doc = roxmltree::Document::parse(svg).unwrap();
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| {
            (
                n.descendants()
                    .filter(|c| c.is_text())
                    .filter_map(|c| c.text())
                    .collect::<String>()
                    .trim()
                    .to_string(),
                n.attributes()
                    .map(|a| (a.name().to_string(), a.value().to_string()))
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn axis_titles_use_subscripts_not_underscores() {
    let r = synthetic();
    let dir = tempfile::tempdir().unwrap();
    let figs = render_all(&r, dir.path()).unwrap();
    for f in &figs {
        let svg = std::fs::read_to_string(&f.svg).unwrap();
        for (t, _) in svg_text_nodes(&svg) {
            assert!(!t.contains('_'), "{}: text '{t}' has an underscore", f.id);
            assert!(!t.contains("sigma"), "{}: text '{t}'", f.id);
        }
    }
    let num = |a: &std::collections::HashMap<String, String>, k: &str| -> f64 {
        a[k].parse().unwrap_or_else(|_| panic!("{k} = {}", a[k]))
    };
    // The subscript is its own element, smaller, starting where its base ends, lowered: for
    // an upright title a larger y, for the rotated y title (reading upwards) a larger x.
    let svg = std::fs::read_to_string(dir.path().join("fig13_strength_vs_fd.svg")).unwrap();
    let nodes = svg_text_nodes(&svg);
    let check = |base: &str, sub: &str, after: &str, rotated: bool| {
        let i = nodes
            .iter()
            .position(|(t, _)| t == base)
            .unwrap_or_else(|| panic!("no '{base}' in {:?}", nodes));
        let (b, s) = (&nodes[i].1, &nodes[i + 1].1);
        assert_eq!(nodes[i + 1].0, sub);
        assert_eq!(b["text-anchor"], "end");
        assert_eq!(s["text-anchor"], "start");
        let (bs, ss) = (num(b, "font-size"), num(s, "font-size"));
        assert!(ss < 0.8 * bs && ss > 0.6 * bs, "sizes {bs} {ss}");
        let (along, across) = if rotated { ("y", "x") } else { ("x", "y") };
        assert_eq!(
            num(b, along),
            num(s, along),
            "{base}: the subscript starts at the base's end"
        );
        assert!(
            num(s, across) >= num(b, across) + 2.0,
            "{base}: subscript not lowered: {b:?} {s:?}"
        );
        if rotated {
            assert!(b["transform"].starts_with("rotate(270"), "{b:?}");
            assert!(s["transform"].starts_with("rotate(270"), "{s:?}");
        }
        if !after.is_empty() {
            let a = &nodes[i + 2];
            assert_eq!(a.0, after);
            // After the subscript, further along the reading direction.
            let sign = if rotated { -1.0 } else { 1.0 };
            assert!(sign * (num(&a.1, along) - num(s, along)) > 0.0, "{a:?}");
        }
    };
    check("3D fractal dimension F", "D", "", false);
    check("Crushing strength σ", "f", "(MPa)", true);
    let svg = std::fs::read_to_string(dir.path().join("fig08_strength_survival.svg")).unwrap();
    let texts: Vec<String> = svg_text_nodes(&svg).into_iter().map(|t| t.0).collect();
    let p = texts
        .iter()
        .position(|t| t == "Probability of survival P")
        .unwrap();
    assert_eq!(texts[p + 1], "s");
}

/// A study too small for fits: three crushed grains (n = 3 for every relation and for the
/// Weibull fit), four fragments of at least two blocks plus one single-block fine, a
/// two-velocity rate sweep and the 18-block rendering.
fn small() -> StudyResults {
    let mut rng = Rng(11);
    let mut r = StudyResults {
        spacing_m: [22e-6; 3],
        ..Default::default()
    };
    let frags: [&[usize]; 3] = [&[3, 1, 2], &[2], &[4]];
    for label in 1..=3u32 {
        let d = 1.2e-3 + 0.2e-3 * label as f64;
        let m = morph(&mut rng, d, 2.7 - 0.05 * label as f64);
        let sigma = (30.0 + 10.0 * label as f64) * 1e6;
        let peak = sigma * m.c_m * m.c_m;
        let mut c = curve(peak, 0.04 * m.c_m, 6, format!("grain {label}"));
        c.peak_index = Some(3);
        r.grains.push(GrainRecord {
            label,
            morphology: m.clone(),
            touches_border: false,
            selected: true,
            crush: Some(CrushOutcome {
                peak_force_n: peak,
                d_strength_m: m.c_m,
                sigma_f_pa: sigma,
                n_blocks: 100,
                n_bonds: 400,
                n_bonds_broken: 50,
                n_primary_fragments: 2,
                n_fragments: frags[label as usize - 1].len(),
                curve: c,
                wall_seconds: 1.0,
                kinetic_ratio: 1e-4,
            }),
            error: None,
        });
        for (id, &nb) in frags[label as usize - 1].iter().enumerate() {
            let dd = 0.3e-3 + 0.1e-3 * id as f64 + 0.05e-3 * label as f64;
            r.fragments.push(FragmentRecord {
                parent_label: label,
                fragment_id: id,
                n_blocks: nb,
                morphology: morph(&mut rng, dd, 2.3 + 0.1 * id as f64),
            });
        }
    }
    let s: Vec<f64> = r
        .grains
        .iter()
        .map(|g| g.crush.as_ref().unwrap().sigma_f_pa)
        .collect();
    r.weibull = vec![weibull("simulation", &s)];
    let sel: Vec<&Morphology> = r.grains.iter().map(|g| &g.morphology).collect();
    let after: Vec<&Morphology> = r
        .fragments
        .iter()
        .filter(|f| f.n_blocks >= 2)
        .map(|f| &f.morphology)
        .collect();
    let xy = |ms: &[&Morphology], fx: fn(&Morphology) -> f64, fy: fn(&Morphology) -> f64| {
        ms.iter().map(|m| (fx(m), fy(m))).collect::<Vec<_>>()
    };
    let d_mm = |m: &Morphology| m.d_eq_m * 1e3;
    let fd = |m: &Morphology| m.fd;
    r.fits.extend(fit(
        "fd_vs_d_before",
        "d_mm",
        "fd",
        &xy(&sel, d_mm, fd),
        &[Model::Linear],
    ));
    r.fits.extend(fit(
        "fd_vs_d_after",
        "d_mm",
        "fd",
        &xy(&after, d_mm, fd),
        &[Model::Linear, Model::Exp],
    ));
    let sfd: Vec<(f64, f64)> = r
        .grains
        .iter()
        .map(|g| (g.morphology.fd, g.crush.as_ref().unwrap().sigma_f_pa / 1e6))
        .collect();
    r.fits.extend(fit(
        "strength_vs_fd",
        "fd",
        "sigma_f_mpa",
        &sfd,
        &[Model::Linear],
    ));
    r.fits.extend(fit(
        "ei_vs_fd_before",
        "fd",
        "ei",
        &xy(&sel, fd, |m| m.ei),
        &[Model::Linear],
    ));
    r.rate_sweep = [0.2, 0.05]
        .iter()
        .map(|&v| (v, curve(80.0, 0.05e-3, 5, format!("v = {v} m/s"))))
        .collect();
    r.rendering = Some(rendering());
    r
}

fn read_csv(p: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut rd = csv::Reader::from_path(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let header = rd.headers().unwrap().iter().map(String::from).collect();
    let rows = rd
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    (header, rows)
}

#[test]
fn every_figure_has_its_data_as_csv() {
    let r = small();
    let (_keep, dir) = out_dir("small");
    let figs = render_all(&r, &dir).unwrap();
    let ids: Vec<&str> = figs.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(
        ids,
        [
            "fig05_loading_rates",
            "fig09b_force_displacement",
            "fig08_strength_survival",
            "fig10_breakage_rendering",
            "fig11_size_histograms",
            "fig12_fd_vs_size",
            "fig13_strength_vs_fd",
            "fig14_shape_vs_fd_before",
            "fig15_shape_vs_fd_after",
        ]
    );
    let mut tables = std::collections::HashMap::new();
    for f in &figs {
        assert_eq!(f.csv(), dir.join(format!("{}.csv", f.id)));
        assert!(f.csv().is_file(), "{}", f.id);
        tables.insert(f.id.clone(), read_csv(&f.csv()));
    }
    let t = |id: &str| &tables[id];
    let f = |s: &str| s.parse::<f64>().unwrap_or_else(|_| panic!("'{s}'"));

    // Curves: every sample (none decimated at this size) plus one peak row per curve.
    let (h, rows) = t("fig05_loading_rates");
    assert_eq!(h, &["curve", "kind", "displacement_mm", "force_n"]);
    assert_eq!(rows.len(), 2 * 5 + 2);
    let (h, rows) = t("fig09b_force_displacement");
    assert_eq!(h, &["curve", "kind", "displacement_mm", "force_n"]);
    assert_eq!(rows.len(), 3 * 6 + 3);
    for g in &r.grains {
        let c = &g.crush.as_ref().unwrap().curve;
        let name = format!("grain {}", g.label);
        let peak: Vec<&Vec<String>> = rows
            .iter()
            .filter(|row| row[0] == name && row[1] == "peak")
            .collect();
        assert_eq!(peak.len(), 1, "{name}");
        assert_eq!(f(&peak[0][2]), c.displacement_m[3] * 1e3);
        assert_eq!(f(&peak[0][3]), c.force_n[3]);
    }

    // Strengths: one row per grain (panel a) and per survival probability (panel b).
    let w = &r.weibull[0];
    let (h, rows) = t("fig08_strength_survival");
    assert_eq!(h, &["source", "kind", "number", "sigma_f_mpa", "p_s"]);
    assert_eq!(rows.len(), 3 + w.survival.len());
    let surv: Vec<(f64, f64)> = rows
        .iter()
        .filter(|row| row[1] == "survival")
        .map(|row| (f(&row[3]), f(&row[4])))
        .collect();
    let want: Vec<(f64, f64)> = w
        .strengths_pa
        .iter()
        .zip(&w.survival)
        .map(|(s, p)| (s / 1e6, *p))
        .collect();
    assert_eq!(surv, want);

    // Rendering: one row per block, with its fragment.
    let (h, rows) = t("fig10_breakage_rendering");
    assert_eq!(h[..2], ["block", "fragment"]);
    assert_eq!(h.len(), 9);
    assert_eq!(rows.len(), 18);
    let rd = r.rendering.as_ref().unwrap();
    for (row, frag) in rows.iter().zip(&rd.fragment_of_block) {
        assert_eq!(row[1], frag.to_string());
    }
    // Block 0 is the cube at (-0.6, -0.6, -0.4) mm of side 0.4 mm: centre (-0.4, -0.4, -0.2).
    for (k, want) in [(2, -0.4), (3, -0.4), (4, -0.2)] {
        assert!((f(&rows[0][k]) - want).abs() < 1e-12, "{:?}", rows[0]);
    }

    // Histograms: contiguous bins whose counts add up to the particles of each set.
    let (h, rows) = t("fig11_size_histograms");
    assert_eq!(h, &["set", "bin_lo_mm", "bin_hi_mm", "count"]);
    for (set, n) in [("before", 3u64), ("after", 4)] {
        let bins: Vec<&Vec<String>> = rows.iter().filter(|row| row[0] == set).collect();
        assert!(!bins.is_empty());
        assert_eq!(
            bins.iter()
                .map(|b| b[3].parse::<u64>().unwrap())
                .sum::<u64>(),
            n
        );
        for p in bins.windows(2) {
            assert_eq!(p[0][2], p[1][1], "{set}: bins not contiguous");
        }
    }

    // Scatter figures: one row per particle (and set), values as plotted.
    let (h, rows) = t("fig12_fd_vs_size");
    assert_eq!(h, &["set", "grain", "fragment", "d_mm", "fd"]);
    assert_eq!(rows.len(), 3 + 4);
    assert_eq!(rows.iter().filter(|row| row[0] == "after").count(), 4);
    let g2 = rows
        .iter()
        .find(|row| row[0] == "before" && row[1] == "2")
        .unwrap();
    assert_eq!(g2[2], "");
    assert_eq!(f(&g2[3]), r.grains[1].morphology.d_eq_m * 1e3);
    assert_eq!(f(&g2[4]), r.grains[1].morphology.fd);
    // The single-block fine (grain 1, fragment 1) is not a particle after breakage.
    assert!(!rows.iter().any(|row| row[1] == "1" && row[2] == "1"));
    let (h, rows) = t("fig13_strength_vs_fd");
    assert_eq!(h, &["grain", "fd", "sigma_f_mpa"]);
    assert_eq!(rows.len(), 3);
    assert_eq!(f(&rows[2][2]), 60.0);
    let (h, rows) = t("fig14_shape_vs_fd_before");
    assert_eq!(h, &["grain", "fd", "ei", "fi", "si"]);
    assert_eq!(rows.len(), 3);
    assert_eq!(f(&rows[0][4]), r.grains[0].morphology.si);
    let (h, rows) = t("fig15_shape_vs_fd_after");
    assert_eq!(h, &["grain", "fragment", "fd", "ei", "fi", "si"]);
    assert_eq!(rows.len(), 4);

    for e in std::fs::read_dir(&dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.ends_with(".tmp"), "{name}");
    }
}

/// Stroke colour of the first fit line (Okabe–Ito bluish green) and of the first data set's
/// Weibull curve (blue), as the SVG backend writes them.
const FIT_COLOUR: &str = "#009E73";
const SET_COLOUR: &str = "#0072B2";

fn polylines_with_stroke(svg: &str, colour: &str) -> usize {
    let doc = roxmltree::Document::parse(svg).unwrap();
    doc.descendants()
        .filter(|n| n.has_tag_name("polyline") && n.attribute("stroke") == Some(colour))
        .count()
}

#[test]
fn fits_of_fewer_than_five_points_are_not_drawn_and_say_so() {
    let small_dir = tempfile::tempdir().unwrap();
    let figs = render_all(&small(), small_dir.path()).unwrap();
    let big_dir = tempfile::tempdir().unwrap();
    render_all(&synthetic(), big_dir.path()).unwrap();
    let read = |d: &Path, id: &str| std::fs::read_to_string(d.join(format!("{id}.svg"))).unwrap();
    let texts = |svg: &str| {
        svg_text_nodes(svg)
            .into_iter()
            .map(|t| t.0)
            .collect::<Vec<_>>()
    };

    // Fig. 13 with 3 crushed grains: no fit line, no fit legend, and the warning.
    let s13 = read(small_dir.path(), "fig13_strength_vs_fd");
    assert_eq!(polylines_with_stroke(&s13, FIT_COLOUR), 0);
    let t13 = texts(&s13);
    assert!(!t13.iter().any(|t| t.starts_with("linear: R²")), "{t13:?}");
    assert!(
        t13.iter()
            .any(|t| t == "Warning: linear fit not drawn: n = 3 < 5"),
        "{t13:?}"
    );
    let cap = &figs
        .iter()
        .find(|f| f.id == "fig13_strength_vs_fd")
        .unwrap()
        .caption;
    assert!(cap.contains("linear fit not drawn: n = 3 < 5"), "{cap}");
    // The same figure with 19 grains draws the fit and warns of nothing.
    let b13 = read(big_dir.path(), "fig13_strength_vs_fd");
    assert!(
        polylines_with_stroke(&b13, FIT_COLOUR) >= 2,
        "fit line and its legend swatch"
    );
    assert!(!b13.contains("not drawn"));

    // Fig. 12 (b): two models fitted on 4 fragments, one warning naming both.
    let t12 = texts(&read(small_dir.path(), "fig12_fd_vs_size"));
    assert!(
        t12.iter()
            .any(|t| t == "Warning: linear, exp fit not drawn: n = 4 < 5"),
        "{t12:?}"
    );
    assert!(t12
        .iter()
        .any(|t| t == "Warning: linear fit not drawn: n = 3 < 5"));

    // Fig. 8: the Weibull curve and the sigma_0 line of the 3 strengths are left out, the
    // survival points are still drawn in panel (b).
    let s8 = read(small_dir.path(), "fig08_strength_survival");
    assert_eq!(polylines_with_stroke(&s8, SET_COLOUR), 0);
    let t8 = texts(&s8);
    assert!(
        t8.iter()
            .any(|t| t == "Warning: simulation Weibull fit not drawn: n = 3 < 5"),
        "{t8:?}"
    );
    assert!(t8.iter().any(|t| t == "(b) probability of survival"));
    assert!(!t8.iter().any(|t| t.starts_with("Weibull: m =")));
    let b8 = read(big_dir.path(), "fig08_strength_survival");
    assert!(polylines_with_stroke(&b8, SET_COLOUR) >= 2);
    assert!(!b8.contains("not drawn"));
}
