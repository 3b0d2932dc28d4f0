//! The chunked pipeline against the in-memory one (issue 19): one chunk must give the in-memory
//! labels exactly (the post-processing on tables is the in-memory post-processing); many small
//! chunks must give the same grains (ARI >= 0.999, same count).

use grainbreak_segment::chunked::{segment_chunked, ChunkOptions, SliceSource, VecStore};
use grainbreak_segment::pipeline::{
    segment, Markers, SaddleMerge, SegmentParams, Threshold, DEFAULT_MERGE_OVER,
};
use grainbreak_segment::score::{score, ScoreOptions};
use grainbreak_volume::phantom::{generate, Packing, PhantomParams};

fn phantom(shape: [usize; 3], n: usize, seed: u64) -> (Vec<u16>, [f64; 3], Vec<u32>) {
    let p = PhantomParams {
        shape,
        n_grains: n,
        packing: Packing::Dense,
        seed,
        d_min_m: 0.3e-3,
        d_max_m: 0.5e-3,
        ..PhantomParams::default()
    };
    let ph = generate(&p).unwrap();
    (
        ph.grey.data().to_vec(),
        ph.grey.spacing_m(),
        ph.labels.data().to_vec(),
    )
}

fn chunked(
    grey: &[u16],
    shape: [usize; 3],
    spacing: [f64; 3],
    params: &SegmentParams,
    core: Option<[usize; 3]>,
    halo: Option<usize>,
) -> (Vec<u32>, grainbreak_segment::chunked::ChunkedSummary) {
    let mut store = VecStore::new(shape);
    let opts = ChunkOptions {
        memory_limit: 1 << 34,
        halo,
        core,
        align: [1; 3],
    };
    let s = segment_chunked(
        &SliceSource { data: grey, shape },
        spacing,
        params,
        &opts,
        &mut store,
        &|_, _, _| {},
    )
    .unwrap();
    (store.labels, s)
}

#[test]
fn one_chunk_is_the_in_memory_segmentation_voxel_for_voxel() {
    let shape = [48, 96, 96];
    let (grey, sp, _) = phantom(shape, 60, 3);
    for params in [
        SegmentParams::default(),
        SegmentParams {
            remove_border: true,
            min_grain_voxels: 300,
            ..SegmentParams::default()
        },
        SegmentParams {
            merge_saddle: None,
            threshold: Threshold::OtsuLevel(0.4),
            ..SegmentParams::default()
        },
        // spam's chain, grainbreak's default until 2026-12-25.
        SegmentParams {
            markers: Markers::HMaxima { h: 1.0 },
            merge_saddle: None,
            merge_over: Some(DEFAULT_MERGE_OVER),
            ..SegmentParams::default()
        },
        SegmentParams {
            merge_saddle: Some(SaddleMerge::Ratio(0.9)),
            ..SegmentParams::default()
        },
    ] {
        let (mem, ms) = segment(&grey, shape, sp, &params, &|_| {}).unwrap();
        let (ch, cs) = chunked(&grey, shape, sp, &params, Some(shape), None);
        assert_eq!(cs.summary.thresholds, ms.thresholds);
        assert_eq!(cs.summary.n_grains, ms.n_grains, "{params:?}");
        assert_eq!(cs.summary.merged, ms.merged);
        assert_eq!(cs.summary.saddle, ms.saddle, "{params:?}");
        assert_eq!(cs.summary.border_grains_removed, ms.border_grains_removed);
        assert_eq!(cs.summary.small_grains_removed, ms.small_grains_removed);
        let diff = mem.iter().zip(&ch).filter(|(a, b)| a != b).count();
        assert_eq!(diff, 0, "{diff} voxels differ with {params:?}");
        assert!(ms.n_grains >= 8, "{} grains", ms.n_grains);
        eprintln!(
            "{} grains, {} merged, {} border",
            ms.n_grains, ms.merged, ms.border_grains_removed
        );
    }
}

#[test]
fn many_chunks_give_the_same_grains_as_the_whole_volume() {
    let shape = [64, 192, 192];
    let (grey, sp, truth) = phantom(shape, 250, 5);
    let params = SegmentParams::default();
    let (mem, ms) = segment(&grey, shape, sp, &params, &|_| {}).unwrap();
    // Cores of 32 x 64 x 64 voxels: 2 x 3 x 3 = 18 chunks; a grain crosses a border.
    let (ch, cs) = chunked(&grey, shape, sp, &params, Some([32, 64, 64]), None);
    assert!(
        cs.plan.core[2] + 2 * cs.plan.halo < shape[2],
        "{:?}",
        cs.plan
    );
    assert_eq!(cs.plan.grid, [2, 3, 3]);
    assert_eq!(
        cs.summary.thresholds, ms.thresholds,
        "global threshold from the cores"
    );
    // The default surface threshold: the cores' interior histograms (each with its one-voxel
    // ring) add up to the whole volume's, so every number it was chosen from is the same.
    let (a, b) = (cs.summary.surface.unwrap(), ms.surface.unwrap());
    assert_eq!(a, b);
    assert!(
        !a.levels_from_class_means && a.level < 0.5 && a.level > 0.4,
        "{a:?}"
    );
    let agree = score(&ch, &mem, shape, ScoreOptions::default()).unwrap();
    let vs_truth_mem = score(&mem, &truth, shape, ScoreOptions::default()).unwrap();
    let vs_truth_ch = score(&ch, &truth, shape, ScoreOptions::default()).unwrap();
    eprintln!(
        "in memory {} grains, chunked {} (halo {}, r_max {:.1}, restarts {}); ARI between them \
         {:.5}; vs truth ARI {:.4} / {:.4}",
        ms.n_grains,
        cs.summary.n_grains,
        cs.plan.halo,
        cs.max_inscribed_radius,
        cs.halo_restarts,
        agree.ari,
        vs_truth_mem.ari,
        vs_truth_ch.ari
    );
    assert_eq!(cs.summary.n_grains, ms.n_grains);
    assert!(agree.ari >= 0.999, "ARI {}", agree.ari);
    // The automatic halo covers 4 x the largest inscribed radius.
    assert!(cs.plan.halo as f64 >= 4.0 * cs.max_inscribed_radius);
}

#[test]
fn a_too_narrow_fixed_halo_is_reported_and_an_automatic_one_widens() {
    let shape = [48, 96, 96];
    let (grey, sp, _) = phantom(shape, 30, 9);
    let params = SegmentParams::default();
    let (_, fixed) = chunked(&grey, shape, sp, &params, Some([24, 48, 48]), Some(3));
    assert!(
        fixed.summary.warnings.iter().any(|w| w.contains("halo")),
        "{:?}",
        fixed.summary.warnings
    );
    assert_eq!(fixed.halo_restarts, 0);
    let (_, auto) = chunked(&grey, shape, sp, &params, Some([24, 48, 48]), None);
    assert!(auto.plan.halo as f64 >= 4.0 * auto.max_inscribed_radius);
    assert!(!auto.summary.warnings.iter().any(|w| w.contains("halo")));
}

#[test]
fn options_that_need_the_whole_volume_are_refused() {
    let shape = [16, 16, 16];
    let grey = vec![0u16; 16 * 16 * 16];
    let opts = ChunkOptions {
        memory_limit: 1 << 30,
        halo: None,
        core: None,
        align: [1; 3],
    };
    for (params, word) in [
        (
            SegmentParams {
                normalize: Some((1.0, 99.0)),
                ..SegmentParams::default()
            },
            "normalis",
        ),
        (
            SegmentParams {
                markers: Markers::PeakLocalMax {
                    min_distance: 3,
                    exclude_border: true,
                },
                ..SegmentParams::default()
            },
            "exclude_border",
        ),
        (
            SegmentParams {
                merge_over: Some(0.7),
                ..SegmentParams::default()
            },
            "spam's merge",
        ),
        (
            SegmentParams {
                resplit_under: Some(1.2),
                ..SegmentParams::default()
            },
            "re-split",
        ),
    ] {
        let mut store = VecStore::new(shape);
        let e = segment_chunked(
            &SliceSource { data: &grey, shape },
            [1e-5; 3],
            &params,
            &opts,
            &mut store,
            &|_, _, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(word), "{e}");
    }
    // A constant volume has no Otsu threshold, chunked or not.
    let mut store = VecStore::new(shape);
    let e = segment_chunked(
        &SliceSource { data: &grey, shape },
        [1e-5; 3],
        &SegmentParams::default(),
        &opts,
        &mut store,
        &|_, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("constant"), "{e}");
    // A memory limit too small for one chunk with its halo.
    let tiny = ChunkOptions {
        memory_limit: 1000,
        ..opts
    };
    let e = segment_chunked(
        &SliceSource { data: &grey, shape },
        [1e-5; 3],
        &SegmentParams::default(),
        &tiny,
        &mut store,
        &|_, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("memory-limit"), "{e}");
}

/// A store that fails at its `fail_at`-th write (counting from 0), after writing the first
/// half of that box: a run killed in the middle of a write.
struct Crashing {
    inner: VecStore,
    writes: usize,
    fail_at: usize,
}

impl grainbreak_segment::chunked::LabelStore for Crashing {
    fn write_box(&mut self, lo: [usize; 3], hi: [usize; 3], data: &[u32]) -> Result<(), String> {
        let n = self.writes;
        self.writes += 1;
        if n == self.fail_at {
            let half_z = lo[0] + (hi[0] - lo[0]).div_ceil(2);
            let len = (half_z - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
            self.inner
                .write_box(lo, [half_z, hi[1], hi[2]], &data[..len])?;
            return Err("killed".into());
        }
        self.inner.write_box(lo, hi, data)
    }
    fn read_box(&mut self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<u32>, String> {
        self.inner.read_box(lo, hi)
    }
    fn begin(&mut self, core: [usize; 3]) -> Result<(), String> {
        self.inner.begin(core)
    }
    fn load_record(&mut self, name: &str) -> Result<Option<String>, String> {
        self.inner.load_record(name)
    }
    fn save_record(&mut self, name: &str, text: &str) -> Result<(), String> {
        self.inner.save_record(name, text)
    }
}

#[test]
fn an_interrupted_run_resumes_to_the_uninterrupted_labels() {
    use grainbreak_segment::chunked::LabelStore;
    let shape = [48, 96, 96];
    let (grey, sp, _) = phantom(shape, 60, 5);
    let params = SegmentParams {
        min_grain_voxels: 300,
        ..SegmentParams::default()
    };
    let core = Some([24, 48, 48]); // 2 x 2 x 2 = 8 chunks
    let (want, ws) = chunked(&grey, shape, sp, &params, core, None);
    assert!(ws.summary.n_grains > 20, "{}", ws.summary.n_grains);
    assert_eq!(ws.halo_restarts, 0);
    let opts = ChunkOptions {
        memory_limit: 1 << 34,
        halo: None,
        core,
        align: [1; 3],
    };
    let src = SliceSource { data: &grey, shape };
    // Killed in the labels pass (5th chunk), in the renumbering (3rd core), and at the last
    // write; each time the same store is handed to a second run.
    for fail_at in [4, 8 + 2, 15] {
        let mut st = Crashing {
            inner: VecStore::new(shape),
            writes: 0,
            fail_at,
        };
        let e = segment_chunked(&src, sp, &params, &opts, &mut st, &|_, _, _| {}).unwrap_err();
        assert!(e.to_string().contains("killed"), "{e}");
        st.fail_at = usize::MAX;
        st.writes = 0;
        let s = segment_chunked(&src, sp, &params, &opts, &mut st, &|_, _, _| {}).unwrap();
        assert_eq!(s.summary.n_grains, ws.summary.n_grains, "fail at {fail_at}");
        assert_eq!(
            s.summary.border_grains_removed,
            ws.summary.border_grains_removed
        );
        let diff = want
            .iter()
            .zip(&st.inner.labels)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            diff, 0,
            "{diff} voxels differ after resuming from write {fail_at}"
        );
        // The chunks done before the kill are not segmented again.
        let done = fail_at.min(8);
        assert_eq!(s.resumed_chunks, done, "fail at {fail_at}");
        // Writes of the resumed run: the labels of the chunks not done, one core recomputed
        // if the kill hit a renumbering write, and the cores not yet renumbered.
        let renumbered = fail_at.saturating_sub(8);
        let recomputed = usize::from(fail_at >= 8);
        assert_eq!(st.writes, (8 - done) + recomputed + (8 - renumbered));
    }
    // A store holding another run's records is refused, not reused.
    let mut st = VecStore::new(shape);
    segment_chunked(&src, sp, &params, &opts, &mut st, &|_, _, _| {}).unwrap();
    let other = SegmentParams {
        min_grain_voxels: 200,
        ..SegmentParams::default()
    };
    let e = segment_chunked(&src, sp, &other, &opts, &mut st, &|_, _, _| {}).unwrap_err();
    assert!(e.to_string().contains("other inputs or parameters"), "{e}");
    assert!(st.load_record("threshold").unwrap().is_some());
}
