//! The segmentation check figure: CT slices with the label outlines over them. On a synthetic
//! payload whose labels and grey values are known pixel by pixel (outline pixels in the PNG
//! and in the SVG's embedded image, the per-slice counts of the CSV), and on a small study of
//! the built-in phantom (the runner samples the slices of the labels it wrote).
//!
//! Set `GRAINBREAK_KEEP_FIGURES=DIR` to keep the figures and reports for inspection.

use std::path::{Path, PathBuf};

use grainbreak_study::figures::{label_colour, render_all, slice_indices};
use grainbreak_study::report::write_report;
use grainbreak_study::results::{SegmentationSlices, SliceSample, StudyResults};

const W: usize = 40;
const H: usize = 30;
const GRAIN_GREY: u8 = 200;
const PORE_GREY: u8 = 40;

/// A 40 x 30 slice with the given labelled rectangles (label, x0..x1, y0..y1), grains bright.
fn slice(z: usize, rects: &[(u32, usize, usize, usize, usize)]) -> SliceSample {
    let mut labels = vec![0u32; W * H];
    let mut grey = vec![PORE_GREY; W * H];
    for &(l, x0, x1, y0, y1) in rects {
        for y in y0..y1 {
            for x in x0..x1 {
                labels[y * W + x] = l;
                grey[y * W + x] = GRAIN_GREY;
            }
        }
    }
    SliceSample {
        z,
        height: H,
        width: W,
        grey,
        labels,
    }
}

/// Three slices of a 64-slice scan at 20 um, downsampled by 2: (a) grains 1 and 2 touching
/// along x = 15, each 10 x 15 pixels; (b) grain 3 alone, 10 x 15 pixels; (c) no grain.
fn payload() -> SegmentationSlices {
    SegmentationSlices {
        volume_shape: [64, 2 * H, 2 * W],
        spacing_m: [20e-6; 3],
        step: 2,
        grey_window: [1000.0, 30000.0],
        slices: vec![
            slice(16, &[(1, 5, 15, 5, 20), (2, 15, 25, 5, 20)]),
            slice(32, &[(3, 20, 30, 10, 25)]),
            slice(47, &[]),
        ],
    }
}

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

fn read_csv(p: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut rd = csv::Reader::from_path(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let header = rd.headers().unwrap().iter().map(String::from).collect();
    let rows = rd
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

#[test]
fn outlines_lie_on_the_label_boundaries() {
    let r = StudyResults {
        segmentation: Some(payload()),
        ..Default::default()
    };
    let (_keep, dir) = out_dir("segmentation_synthetic");
    let figs = render_all(&r, &dir).unwrap();
    let ids: Vec<&str> = figs.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(ids, ["segmentation_slices"]);
    let fig = &figs[0];
    assert!(fig.png.is_file() && fig.svg.is_file() && fig.csv().is_file());
    assert!(
        fig.caption.contains("z-slices 16, 32, 47"),
        "{}",
        fig.caption
    );
    assert!(fig.caption.contains("voxel size 20 µm"), "{}", fig.caption);

    // One CSV row per slice with the counts of the drawn pixels.
    let (h, rows) = read_csv(&fig.csv());
    assert_eq!(rows.len(), 3);
    let get = |row: &[String], name: &str| row[col(&h, name)].clone();
    let num = |row: &[String], name: &str| get(row, name).parse::<f64>().unwrap();
    let zs: Vec<String> = rows.iter().map(|r| get(r, "z")).collect();
    assert_eq!(zs, ["16", "32", "47"]);
    let n: Vec<String> = rows.iter().map(|r| get(r, "n_labels_in_slice")).collect();
    assert_eq!(n, ["2", "1", "0"]);
    // 2 x 150, 150 and 0 of 1200 pixels.
    let fg: Vec<f64> = rows.iter().map(|r| num(r, "foreground_fraction")).collect();
    assert_eq!(fg, [0.25, 0.125, 0.0]);
    // Every pixel on a 10 x 15 rectangle's rim is outline: 2 (10 + 15) - 4 = 46 per grain
    // (the two touching grains both keep their rim along the shared edge).
    let o: Vec<String> = rows.iter().map(|r| get(r, "outline_pixels")).collect();
    assert_eq!(o, ["92", "46", "0"]);
    assert!((num(&rows[1], "z_mm") - 32.0 * 0.02).abs() < 1e-12);

    // The PNG: where the CSV says each slice lies, slice pixel (x, y) is a k x k block.
    let png = image::open(&fig.png).unwrap().to_rgb8();
    for row in &rows {
        assert_eq!(get(row, "slice_width_px"), W.to_string());
        assert_eq!(get(row, "slice_height_px"), H.to_string());
        assert_eq!(
            num(row, "png_width_px") / W as f64,
            num(row, "png_height_px") / H as f64
        );
    }
    let at = |s: usize, x: usize, y: usize| -> [u8; 3] {
        let row = &rows[s];
        let (l, t) = (num(row, "png_left_px"), num(row, "png_top_px"));
        let k = num(row, "png_width_px") / W as f64;
        assert!(k >= 2.0 && k.fract() == 0.0, "scale {k}");
        // The centre of the block, then its corner: the whole block has one colour.
        let c = png
            .get_pixel(
                (l + (x as f64 + 0.5) * k) as u32,
                (t + (y as f64 + 0.5) * k) as u32,
            )
            .0;
        let corner = png
            .get_pixel((l + x as f64 * k) as u32, (t + y as f64 * k) as u32)
            .0;
        assert_eq!(c, corner, "slice {s} pixel ({x}, {y})");
        c
    };
    let (c1, c2, c3) = (label_colour(1), label_colour(2), label_colour(3));
    // Grain 1: left rim, top rim, and the column along grain 2; grain 2 just across it.
    assert_eq!(at(0, 5, 12), c1);
    assert_eq!(at(0, 10, 5), c1);
    assert_eq!(at(0, 14, 12), c1);
    assert_eq!(at(0, 15, 12), c2);
    assert_eq!(at(0, 24, 19), c2);
    // Inside the grains and in the pore: the grey value, no outline.
    assert_eq!(at(0, 10, 12), [GRAIN_GREY; 3]);
    assert_eq!(at(0, 20, 12), [GRAIN_GREY; 3]);
    assert_eq!(at(0, 2, 2), [PORE_GREY; 3]);
    assert_eq!(at(1, 20, 18), c3);
    assert_eq!(at(1, 25, 18), [GRAIN_GREY; 3]);
    assert_eq!(at(2, 10, 12), [PORE_GREY; 3]);
    assert_ne!(c1, c2);

    // The SVG embeds each slice as a PNG image at the CSV's place, under everything drawn.
    let svg = std::fs::read_to_string(&fig.svg).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let elems: Vec<roxmltree::Node> = doc
        .root_element()
        .children()
        .filter(|n| n.is_element())
        .collect();
    assert_eq!(elems[0].tag_name().name(), "rect", "background first");
    let images: Vec<&roxmltree::Node> = elems.iter().filter(|n| n.has_tag_name("image")).collect();
    assert_eq!(images.len(), 3);
    assert!(elems[1..4].iter().all(|n| n.has_tag_name("image")));
    for (img, row) in images.iter().zip(&rows) {
        for (attr, column) in [
            ("x", "png_left_px"),
            ("y", "png_top_px"),
            ("width", "png_width_px"),
            ("height", "png_height_px"),
        ] {
            assert_eq!(img.attribute(attr).unwrap(), get(row, column), "{attr}");
        }
    }
    use base64::Engine as _;
    let href = images[0].attribute("href").unwrap();
    let b64 = href.strip_prefix("data:image/png;base64,").unwrap();
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .unwrap();
    let embedded = image::load_from_memory(&bytes).unwrap().to_rgb8();
    assert_eq!(embedded.dimensions(), (W as u32, H as u32));
    assert_eq!(embedded.get_pixel(14, 12).0, c1);
    assert_eq!(embedded.get_pixel(15, 12).0, c2);
    assert_eq!(embedded.get_pixel(10, 12).0, [GRAIN_GREY; 3]);

    // The report lists it with its caption.
    write_report(&r, &figs, "", &dir).unwrap();
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("id=\"segmentation_slices\""));
    assert!(html.contains("Figure 1: Segmentation check: CT slices with the grain outlines"));
    assert!(html.contains("z-slices 16, 32, 47 (counted from 0) of the 64-slice CT volume"));
}

#[test]
fn no_slices_no_figure_and_bad_slices_are_an_error() {
    // Label or mesh input: no grey volume, so nothing to check against.
    let dir = tempfile::tempdir().unwrap();
    assert!(render_all(&StudyResults::default(), dir.path())
        .unwrap()
        .is_empty());
    assert!(!dir.path().join("segmentation_slices.png").exists());

    let mut p = payload();
    p.slices[1].labels.pop();
    let r = StudyResults {
        segmentation: Some(p),
        ..Default::default()
    };
    let e = render_all(&r, dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("segmentation_slices") && e.contains("z = 32"),
        "{e}"
    );
}

/// The whole study on a small phantom: the runner samples the quartile slices of the grey
/// volume and of the labels it segmented, and the report shows the figure.
#[test]
fn phantom_study_has_the_segmentation_figure() {
    let (_keep, d) = out_dir("segmentation_phantom");
    let out = d.join("out");
    let text = "[input]\nphantom_shape = \"40x96x96\"\nphantom_grains = 12\nphantom_seed = 3\n\
                [select]\nd_min_mm = 0.0\nd_max_mm = 100.0\ndrop_border = false\nmax_grains = 1\n\
                [crush]\nn_blocks = 16\nseed = 1\nplaten_velocity_m_s = 0.4\n\
                [crush.cut]\nsliver_volume_ratio = 0.02\n";
    let cfg = grainbreak_study::config::StudyConfig::from_toml(text).unwrap();
    let o = grainbreak_study::runner::run_study(
        &cfg,
        text,
        &grainbreak_study::runner::RunOptions {
            out: out.clone(),
            resume: false,
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap();
    let seg = o
        .results
        .segmentation
        .as_ref()
        .expect("slices of the phantom");
    assert_eq!(seg.volume_shape, [40, 96, 96]);
    assert_eq!(seg.step, 1);
    assert_eq!(seg.spacing_m, o.results.spacing_m);
    let zs: Vec<usize> = seg.slices.iter().map(|s| s.z).collect();
    assert_eq!(zs, slice_indices(40));
    assert_eq!(zs, [10, 20, 29]);
    // The stored labels are the slices of labels.tif, the segmentation the study measured.
    let labels = grainbreak_volume::read_volume(&out.join("labels.tif"), &Default::default())
        .unwrap()
        .into_labels()
        .unwrap();
    let plane = 96 * 96;
    for s in &seg.slices {
        assert_eq!(
            s.labels,
            labels.data()[s.z * plane..(s.z + 1) * plane],
            "z = {}",
            s.z
        );
        // Grains are brighter than the pores: the window spreads them apart.
        let (mut fg, mut bg) = ((0.0, 0), (0.0, 0));
        for (g, l) in s.grey.iter().zip(&s.labels) {
            let acc = if *l != 0 { &mut fg } else { &mut bg };
            acc.0 += *g as f64;
            acc.1 += 1;
        }
        assert!(fg.1 > 0 && bg.1 > 0, "z = {}: grains and pores", s.z);
        assert!(
            fg.0 / fg.1 as f64 > bg.0 / bg.1 as f64 + 60.0,
            "z = {}: grain {} vs pore {}",
            s.z,
            fg.0 / fg.1 as f64,
            bg.0 / bg.1 as f64
        );
    }
    let csv = out.join("figures/segmentation_slices.csv");
    let (h, rows) = read_csv(&csv);
    assert_eq!(rows.len(), 3);
    for (row, s) in rows.iter().zip(&seg.slices) {
        let distinct: std::collections::BTreeSet<u32> =
            s.labels.iter().copied().filter(|&l| l != 0).collect();
        assert_eq!(row[col(&h, "z")], s.z.to_string());
        assert_eq!(
            row[col(&h, "n_labels_in_slice")],
            distinct.len().to_string()
        );
        assert!(!distinct.is_empty());
    }
    assert!(out.join("figures/segmentation_slices.png").is_file());
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("id=\"segmentation_slices\""));
}
