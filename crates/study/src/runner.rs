//! The study runner: volume -> labels -> measured grains -> selection -> every selected grain
//! crushed (in parallel, each into its own folder, atomically, resumable) -> fragments ->
//! strength statistics and fits -> tables, figures, report, manifest.

use crate::config::StudyConfig;
use crate::error::stage;
use crate::results::{GrainRecord, StudyResults};
use grainbreak_morph::TriMesh;
use rayon::prelude::*;
use std::time::Instant;

use crate::analyse::analyse;
pub use crate::error::StudyError;
use crate::grain_crush::{
    crush_grain, fingerprint_of, previous_result, write_result, GrainJobResult,
};
use crate::plan::*;
pub use crate::plan::{Part, RunOptions, StudyOutput};
pub use crate::progress::Observer;
use crate::progress::Progress;
pub use crate::reconstruct::check_inputs;
use crate::reconstruct::*;
use crate::results::write_json;

/// Run a whole study into `opts.out`: reconstruct (or read) the grains, measure them, select,
/// crush every selected grain (Table 1 of the paper by default), fit sigma_f = F_f / d^2 with
/// Weibull's law and F_D against size, strength and shape, and write the tables, figures and
/// report (the paper's sections 2.3-3.4).
///
/// # Examples
///
/// The built-in phantom (12 grains in 40 x 96 x 96 voxels), one grain crushed with 16 blocks:
///
/// ```
/// use grainbreak_study::config::StudyConfig;
/// use grainbreak_study::runner::{run_study, RunOptions};
/// let text = "[input]\nphantom_shape = \"40x96x96\"\nphantom_grains = 12\nphantom_seed = 3\n\
///             [select]\nd_min_mm = 0.0\nd_max_mm = 100.0\ndrop_border = false\nmax_grains = 1\n\
///             [crush]\nn_blocks = 16\nseed = 1\nplaten_velocity_m_s = 0.4\n";
/// let cfg = StudyConfig::from_toml(text).unwrap();
/// let dir = tempfile::tempdir().unwrap();
/// let opts = RunOptions { out: dir.path().join("study"), quiet: true, ..Default::default() };
/// let o = run_study(&cfg, text, &opts).unwrap();
/// assert_eq!(o.n_crushed, 1);
/// let crushed: Vec<_> = o.results.grains.iter().filter_map(|g| g.crush.as_ref()).collect();
/// assert!(crushed[0].sigma_f_pa > 0.0 && crushed[0].peak_force_n > 0.0);
/// assert!(dir.path().join("study/report.html").exists());
/// ```
pub fn run_study(
    cfg: &StudyConfig,
    cfg_text: &str,
    opts: &RunOptions,
) -> Result<StudyOutput, StudyError> {
    run_study_observed(cfg, cfg_text, opts, None)
}

/// [`run_study`] telling `observer` the stages and grains as they go (see [`Observer`]).
pub fn run_study_observed(
    cfg: &StudyConfig,
    cfg_text: &str,
    opts: &RunOptions,
    observer: Option<Observer>,
) -> Result<StudyOutput, StudyError> {
    cfg.validate()?;
    check_inputs(cfg)?;
    let t0 = Instant::now();
    let out = &opts.out;
    std::fs::create_dir_all(out.join("grains"))
        .map_err(|e| stage("output")(format!("{}: {e}", out.display())))?;
    // manifest.json is the study's completion mark: the old one goes before anything is
    // rewritten and the new one is written last, so a folder without it is incomplete.
    match std::fs::remove_file(out.join("manifest.json")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(stage("output")(format!("{}: {e}", out.display())))
        }
        _ => {}
    }
    // A shard or a merge runs on the planned study's own config.toml: it is read, not rewritten.
    if !matches!(opts.part, Part::Shard { .. } | Part::Merge) {
        grainbreak_volume::atomic::write_atomic_bytes(
            &out.join("config.toml"),
            cfg_text.as_bytes(),
        )
        .map_err(stage("output"))?;
    }
    let mut log = Vec::new();
    let stages = if cfg.input.meshes.is_some() {
        1
    } else if cfg.input.labels.is_some() {
        2
    } else {
        3
    } + 2
        + (!cfg.rate_sweep.velocities_m_s.is_empty()) as u64
        + cfg.calibrate.target_sigma0.is_some() as u64;
    let mut progress = Progress::new(opts.quiet, stages);
    progress.observer = observer;
    let grains = match opts.part {
        Part::All => reconstruct(cfg, out, &progress, &mut log)?,
        Part::Plan { .. } => {
            let g = reconstruct(cfg, out, &progress, &mut log)?;
            write_grains_cache(cfg, out, &g)?;
            g
        }
        Part::Shard { .. } | Part::Merge => {
            let g = read_grains_cache(cfg, out)?;
            for _ in 0..reconstruct_stages(cfg) {
                progress.stage_done()?;
            }
            g
        }
    };
    // Selection.
    let (lo, hi) = (
        cfg.select.d_min_mm * 1e-3 * grains.size_scale,
        cfg.select.d_max_mm * 1e-3 * grains.size_scale,
    );
    let mut selected: Vec<usize> = grains
        .items
        .iter()
        .enumerate()
        .filter(|(_, (_, m, border, _))| {
            m.d_eq_m >= lo && m.d_eq_m <= hi && !(cfg.select.drop_border && *border)
        })
        .map(|(i, _)| i)
        .collect();
    if selected.is_empty() && !grains.items.is_empty() {
        return Err(empty_selection(&grains, lo, hi, cfg.select.drop_border));
    }
    if cfg.select.max_grains > 0 {
        selected.truncate(cfg.select.max_grains);
    }
    let pitch = grains.pitch_m;
    let bc = box_opts(cfg);
    // Optional calibration on part of the selection; every later stage then uses the
    // calibrated strengths (the crush, the rate sweep, the fingerprints).
    let t = Instant::now();
    let candidates: Vec<(u32, f64, &TriMesh)> = selected
        .iter()
        .map(|&i| {
            let (label, m, _, mesh) = &grains.items[i];
            (*label, m.d_eq_m, mesh)
        })
        .collect();
    let calibrated = crate::calibrate_stage::run_calibration(cfg, &candidates, out, &progress)?;
    let calibrated_cfg;
    let (cfg, calibration) = match calibrated {
        Some((params, c)) => {
            log.push(("calibrate".into(), t.elapsed().as_secs_f64()));
            progress.stage_done()?;
            calibrated_cfg = StudyConfig {
                crush: params,
                ..cfg.clone()
            };
            (&calibrated_cfg, Some(c))
        }
        None => (cfg, None),
    };
    let first = selected.first().copied();
    if let Part::Plan { shards } = opts.part {
        return write_plan(out, &grains, &selected, shards, t0);
    }
    // A shard crushes every `shards`-th selected grain (the same split `write_plan` wrote).
    let to_crush: Vec<usize> = match opts.part {
        Part::Shard { index, shards } => selected
            .iter()
            .enumerate()
            .filter(|(k, _)| k % shards == index)
            .map(|(_, &i)| i)
            .collect(),
        _ => selected.clone(),
    };
    let resume = opts.resume || matches!(opts.part, Part::Shard { .. } | Part::Merge);
    // Crushing, in parallel over grains; each grain's folder is complete or absent.
    let t = Instant::now();
    let pb = progress.stage(to_crush.len() as u64, "crush");
    type Job = (usize, Result<(GrainJobResult, bool), String>);
    let jobs: Vec<Job> = to_crush
        .par_iter()
        .map(|&i| {
            // Asked to stop: the grains not started are left for a resumed run.
            if progress.is_stopped() {
                return (i, Err("interrupted".into()));
            }
            let (label, _, _, mesh) = &grains.items[i];
            let dir = out.join("grains").join(format!("label_{label:05}"));
            // The ParaView frames are part of a grain's outputs, so they enter its fingerprint.
            let mut base = cfg.crush.clone();
            if cfg.paraview.labels.contains(label) {
                base.vtk_every = cfg.paraview.every_steps;
            }
            let fp = fingerprint_of(&base, cfg, mesh, *label);
            let result_path = dir.join("result.json");
            if let Some(prev) = resume.then(|| previous_result(&result_path, &fp)).flatten() {
                pb.inc(1);
                return (i, Ok((prev, true)));
            }
            if opts.part == Part::Merge {
                // A grain its shard failed on is a failed grain, as in a local run; one
                // without any trace was never crushed.
                let why = std::fs::read_to_string(dir.join("error.txt"))
                    .unwrap_or_else(|_| NOT_CRUSHED.into());
                return (i, Err(why));
            }
            let mut params = base;
            // Each grain its own seed stream, fixed by the label: the same grain gets the same
            // blocks whatever the order or thread count.
            params.seed = cfg.crush.seed.wrapping_add(*label as u64);
            let r = std::fs::create_dir_all(&dir)
                .map_err(|e| e.to_string())
                .and_then(|_| {
                    crush_grain(
                        *label,
                        mesh,
                        &params,
                        crate::reconstruct::fd_grid(cfg, pitch),
                        &bc,
                        Some(i) == first,
                        cfg.strength.diameter == "d-eq",
                        &dir,
                    )
                })
                .and_then(|(crush, fragments, rendering, view)| {
                    let res = GrainJobResult {
                        label: *label,
                        fingerprint: fp,
                        crush,
                        fragments,
                        rendering,
                        view,
                    };
                    write_result(&result_path, &res)?;
                    let _ = std::fs::remove_file(dir.join("error.txt"));
                    Ok((res, false))
                });
            if let Err(e) = &r {
                let _ = grainbreak_volume::atomic::write_atomic_bytes(
                    &dir.join("error.txt"),
                    e.as_bytes(),
                );
            }
            pb.inc(1);
            progress.observe(
                "crush",
                Some(pb.position() as f64 / selected.len().max(1) as f64),
            );
            (i, r)
        })
        .collect();
    pb.finish_and_clear();
    log.push(("crush".into(), t.elapsed().as_secs_f64()));
    progress.stage_done()?;
    if opts.part == Part::Merge {
        let missing: Vec<u32> = jobs
            .iter()
            .filter(|(_, r)| matches!(r, Err(e) if e == NOT_CRUSHED))
            .map(|(i, _)| grains.items[*i].0)
            .collect();
        if !missing.is_empty() {
            return Err(stage("merge")(format!(
                "{} of {} selected grains are not crushed yet (labels {:?}); run their shards \
                 (shards.json) first",
                missing.len(),
                selected.len(),
                missing
            )));
        }
    }
    if let Part::Shard { .. } = opts.part {
        let n_failed = jobs.iter().filter(|(_, r)| r.is_err()).count();
        let n_resumed = jobs
            .iter()
            .filter(|(_, r)| matches!(r, Ok((_, true))))
            .count();
        progress.finish();
        return Ok(StudyOutput {
            results: StudyResults::default(),
            n_crushed: jobs.len() - n_failed,
            n_failed,
            n_resumed,
            wall_s: t0.elapsed().as_secs_f64(),
            report: None,
        });
    }
    // The optional loading-rate sweep (Fig. 5) on one selected grain.
    let t = Instant::now();
    let sweep = crate::rate_sweep::run_rate_sweep(
        cfg,
        &candidates,
        pitch,
        &bc,
        out,
        opts.resume,
        &progress,
    );
    if !cfg.rate_sweep.velocities_m_s.is_empty() {
        log.push(("rate sweep".into(), t.elapsed().as_secs_f64()));
        progress.stage_done()?;
    }
    let lab = crate::lab_input::load_lab(&cfg.lab);
    let mut results = StudyResults {
        spacing_m: grains.spacing_m,
        voxel_size_source: grains.voxel_source.clone(),
        rate_sweep: sweep.curves,
        lab_curves: lab.curves,
        lab_strengths_pa: lab.strengths_pa,
        lab_issues: lab.issues,
        input_issues: grains.issues.clone(),
        rate_sweep_errors: sweep.errors,
        segmentation: grains.slices.clone(),
        calibration,
        ..Default::default()
    };
    let mut by_index: std::collections::HashMap<usize, Result<(GrainJobResult, bool), String>> =
        jobs.into_iter().collect();
    let (mut n_crushed, mut n_failed, mut n_resumed) = (0, 0, 0);
    for (i, (label, m, border, _)) in grains.items.iter().enumerate() {
        let mut g = GrainRecord {
            label: *label,
            morphology: m.clone(),
            touches_border: *border,
            selected: selected.contains(&i),
            crush: None,
            error: None,
        };
        match by_index.remove(&i) {
            Some(Ok((job, resumed))) => {
                n_crushed += 1;
                n_resumed += resumed as usize;
                g.crush = Some(job.crush);
                results.fragments.extend(job.fragments);
                if job.rendering.is_some() && results.rendering.is_none() {
                    results.rendering = job.rendering;
                }
                results.views.extend(job.view);
            }
            Some(Err(e)) => {
                n_failed += 1;
                g.error = Some(e);
            }
            None => {}
        }
        results.grains.push(g);
    }
    let t = Instant::now();
    analyse(&mut results, cfg);
    crate::tables::write_tables(&results, out).map_err(stage("tables"))?;
    let figs =
        crate::figures::render_all(&results, &out.join("figures")).map_err(stage("figures"))?;
    let report = crate::report::write_report(&results, &figs, cfg_text, out)
        .map_err(stage("report"))
        .map(|_| out.join("report.html"))?;
    log.push(("analyse+report".into(), t.elapsed().as_secs_f64()));
    progress.stage_done()?;
    progress.finish();
    let wall_s = t0.elapsed().as_secs_f64();
    let manifest = serde_json::json!({
        "grainbreak_version": env!("CARGO_PKG_VERSION"),
        "inputs": {"volume": cfg.input.volume, "labels": cfg.input.labels, "meshes": cfg.input.meshes, "phantom": cfg.input.volume.is_none() && cfg.input.labels.is_none() && cfg.input.meshes.is_none()},
        "config": cfg,
        "seeds": {"phantom": cfg.input.phantom_seed, "crush_base": cfg.crush.seed, "per_grain": "crush.seed + label"},
        "threads": rayon::current_num_threads(),
        "n_grains": results.grains.len(),
        "n_selected": selected.len(),
        "n_crushed": n_crushed,
        "n_failed": n_failed,
        "n_resumed": n_resumed,
        "selection_d_range_m": [lo, hi],
        "size_scale": grains.size_scale,
        "box_count_pitch_m": pitch,
        "box_count_voxels_across": cfg.fractal.normalise_vox,
        "voxel_size_m": grains.spacing_m,
        "voxel_size_source": grains.voxel_source,
        "input_issues": grains.issues,
        "lab_issues": results.lab_issues,
        "stage_seconds": log,
        "wall_s": wall_s,
    });
    write_json(&out.join("manifest.json"), &manifest)?;
    Ok(StudyOutput {
        results,
        n_crushed,
        n_failed,
        n_resumed,
        wall_s,
        report: Some(report),
    })
}
