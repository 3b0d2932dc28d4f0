//! The run loop and the failure monitor: the filtered platen force tracked every step (peak,
//! drop, split rules), the output rows and the quasi-static figures sampled from it.

use super::*;

/// One sample of the failure monitor: filtered platen forces and the energies at a step.
#[derive(Clone, Copy, Debug)]
pub(super) struct MonitorSample {
    step: u64,
    force_top_n: f64,
    force_bottom_n: f64,
    kinetic_j: f64,
    strain_j: f64,
}

/// Quasi-static figures of a run before its peak.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct QuasiStatic {
    /// Largest |F_top - F_bottom| / mean over the monitor samples (one per filter window of
    /// closure) before the peak with a force above 20 % of it.
    pub max_force_mismatch: f64,
    /// Largest kinetic / strain energy ratio over the same rows.
    pub max_kinetic_strain_ratio: f64,
}

/// What a run records for its outputs. Sampled from the state the monitor tracks every step,
/// so how often rows are written never changes the peak or the failure step.
#[derive(Clone, Debug, Default)]
pub struct Recorder {
    /// Force-displacement rows, every `record_every` steps and the last.
    pub rows: Vec<FdRow>,
    /// Every bond failure, in order.
    pub breaks: Vec<BreakEvent>,
    /// Recorded poses every `vtk_every` steps.
    pub frames: Vec<Frame>,
}

/// The failure monitor: the low-pass filtered platen forces, the peak and the rules that
/// declare the failure (force drop after the peak, split of the largest fragment), evaluated
/// every step.
#[derive(Clone, Debug)]
pub struct FailureMonitor {
    /// Low-pass of the platen forces that the peak and the failure rules read.
    pub(super) force_filter: ForceFilter,
    /// Closure at which the failure rules are evaluated next (once per filter window).
    pub(super) next_check_closure_m: f64,
    /// Filtered forces and energies sampled once per filter window of closure, for the
    /// quasi-static figures (independent of the output rows), and the next sampling closure.
    pub(super) samples: Vec<MonitorSample>,
    pub(super) next_sample_closure_m: f64,
    /// Filtered top platen force at the current step (N): the time-weighted mean over the
    /// last `force_window_closure_ratio` of closure.
    pub avg_top_n: f64,
    /// Filtered bottom platen force (N).
    pub avg_bot_n: f64,
    /// Peak filtered platen force (N), tracked every step.
    pub peak_force_n: f64,
    /// Closure at the peak (m).
    pub peak_closure_m: f64,
    /// Step of the peak.
    pub peak_step: u64,
    pub(super) drop_closure_m: Option<f64>,
    /// The rule that declared the failure, once it has.
    pub failure_rule: Option<FailureRule>,
    /// Broken-bond count at the last fragment check, and the largest bonded fragment's share
    /// of the grain volume then (the check reruns only when bonds have broken since).
    pub(super) split_checked_broken: usize,
    pub(super) largest_fragment_ratio: f64,
}

impl FailureMonitor {
    /// A monitor whose force filter averages over `window_m` of platen closure.
    pub(super) fn new(window_m: f64) -> Self {
        FailureMonitor {
            force_filter: ForceFilter::new(window_m),
            next_check_closure_m: 0.0,
            samples: Vec::new(),
            next_sample_closure_m: 0.0,
            avg_top_n: 0.0,
            avg_bot_n: 0.0,
            peak_force_n: 0.0,
            peak_closure_m: 0.0,
            peak_step: 0,
            drop_closure_m: None,
            failure_rule: None,
            split_checked_broken: 0,
            largest_fragment_ratio: 1.0,
        }
    }
}

impl Crusher {
    fn record(&mut self) -> Result<(), DemError> {
        let ke = self.kinetic_j();
        if !ke.is_finite()
            || self
                .bodies
                .iter()
                .any(|b| !b.x.is_finite() || !b.v.is_finite())
        {
            return Err(DemError::Unstable {
                step: self.step_count,
                reason: "non-finite block state".into(),
            });
        }
        if self.platens_enabled && ke > 2.0 * self.work_j + 1e-12 {
            return Err(DemError::Unstable {
                step: self.step_count,
                reason: format!(
                    "kinetic energy {ke:.3e} J exceeds twice the work done by the platens ({:.3e} J): \
                     energy blow-up (time step too large?)",
                    self.work_j
                ),
            });
        }
        self.recorder.rows.push(FdRow {
            step: self.step_count,
            time_s: self.time_s,
            gap_m: self.z_top_m - self.z_bot_m,
            displacement_m: self.closure_m(),
            force_top_n: self.monitor.avg_top_n,
            force_bottom_n: self.monitor.avg_bot_n,
            kinetic_j: ke,
            strain_j: self.strain_j,
            broken_tension: self.n_tension,
            broken_shear: self.n_shear,
        });
        Ok(())
    }

    /// Run until failure, the closure limit or the step limit; `progress` is called at every
    /// recorded row.
    pub fn run(&mut self, mut progress: impl FnMut(&Progress)) -> Result<StopReason, DemError> {
        self.run_until(|p| {
            progress(p);
            true
        })
    }

    /// [`Crusher::run`] with a callback that may stop the run: returning `false` ends it with
    /// [`DemError::Interrupted`] (a user's Ctrl-C; the crusher is then mid-run, not finished).
    pub fn run_until(
        &mut self,
        mut progress: impl FnMut(&Progress) -> bool,
    ) -> Result<StopReason, DemError> {
        self.record()?;
        loop {
            if self.p.vtk_every > 0 && self.step_count % self.p.vtk_every == 0 {
                let fr = self.frame_now();
                self.recorder.frames.push(fr);
            }
            let t_before = self.time_s;
            self.step()?;
            // The monitor runs every step on the filtered force; rows only sample it, so the
            // peak and the failure step do not depend on `record_every`.
            let closure = self.closure_m();
            (self.monitor.avg_top_n, self.monitor.avg_bot_n) = self.monitor.force_filter.push(
                closure,
                self.time_s - t_before,
                self.force_top_n,
                self.force_bottom_n,
            );
            let f = 0.5 * (self.monitor.avg_top_n + self.monitor.avg_bot_n);
            if f > self.monitor.peak_force_n {
                self.monitor.peak_force_n = f;
                self.monitor.peak_closure_m = closure;
                self.monitor.peak_step = self.step_count;
            }
            if closure >= self.monitor.next_sample_closure_m {
                self.monitor.next_sample_closure_m =
                    closure + self.p.force_window_closure_ratio * self.gap0_m;
                self.monitor.samples.push(MonitorSample {
                    step: self.step_count,
                    force_top_n: self.monitor.avg_top_n,
                    force_bottom_n: self.monitor.avg_bot_n,
                    kinetic_j: self.kinetic_j(),
                    strain_j: self.strain_j,
                });
            }
            let at_record = self.step_count % self.p.record_every == 0;
            if at_record {
                self.record()?;
                let go_on = progress(&Progress {
                    step: self.step_count,
                    closure_ratio: closure / self.gap0_m,
                    force_n: f,
                    peak_n: self.monitor.peak_force_n,
                    broken: self.n_tension + self.n_shear,
                });
                if !go_on {
                    return Err(DemError::Interrupted {
                        step: self.step_count,
                    });
                }
            }
            // The failure rules (fragment graphs: costlier than a step) are evaluated once per
            // filter window of closure, a physical cadence independent of the output.
            let broken = self.n_tension + self.n_shear;
            if closure >= self.monitor.next_check_closure_m
                && self.monitor.drop_closure_m.is_none()
                && broken as f64
                    >= (MIN_BROKEN_FRACTION_FOR_FAILURE * self.n_deformable_bonds as f64).max(1.0)
                && closure > self.monitor.peak_closure_m
            {
                self.monitor.next_check_closure_m =
                    closure + self.p.force_window_closure_ratio * self.gap0_m;
                if self.p.split_largest_ratio > 0.0 && broken != self.monitor.split_checked_broken {
                    self.monitor.split_checked_broken = broken;
                    self.monitor.largest_fragment_ratio = self.largest_fragment_ratio_now();
                }
                // A drop with the grain still in one piece is a corner crushed at a platen
                // (load builds up again), not the splitting failure: the drop counts only
                // once the loose fragment graph holds two primary fragments.
                if f < self.p.drop_fraction * self.monitor.peak_force_n
                    && self.loose_primary_fragments_now() >= 2
                {
                    self.monitor.drop_closure_m = Some(closure);
                    self.monitor.failure_rule = Some(FailureRule::ForceDrop);
                } else if self.monitor.largest_fragment_ratio < self.p.split_largest_ratio {
                    self.monitor.drop_closure_m = Some(closure);
                    self.monitor.failure_rule = Some(FailureRule::Split);
                }
            }
            let reason = if self
                .monitor
                .drop_closure_m
                .is_some_and(|c| closure >= c + self.p.post_drop_closure_ratio * self.gap0_m)
            {
                Some(StopReason::Failure)
            } else if closure >= self.p.max_closure_ratio * self.gap0_m {
                Some(StopReason::MaxClosure)
            } else if self.step_count >= self.p.max_steps {
                Some(StopReason::MaxSteps)
            } else {
                None
            };
            if let Some(r) = reason {
                if !at_record {
                    self.record()?;
                }
                // The time series runs to the end of the run.
                if self.p.vtk_every > 0
                    && self
                        .recorder
                        .frames
                        .last()
                        .is_none_or(|f| f.step != self.step_count)
                {
                    let fr = self.frame_now();
                    self.recorder.frames.push(fr);
                }
                return Ok(r);
            }
        }
    }

    /// Volumes of the fragments of the strict (or, with `loose`, the loose) intact-bond graph,
    /// as fractions of the grain volume; rigid links count as intact bonds that never break.
    fn fragment_volume_ratios(&self, loose: bool) -> Vec<f64> {
        let n = self.bodies.len();
        let label = crate::fragments::components(n, self.intact_edges(loose));
        let mut vol = vec![0.0f64; n];
        for (i, &l) in label.iter().enumerate() {
            vol[l] += self.model.blocks[i].volume_m3;
        }
        let total: f64 = vol.iter().sum();
        if total > 0.0 {
            vol.iter().map(|v| v / total).filter(|&r| r > 0.0).collect()
        } else {
            vec![1.0]
        }
    }

    /// Share of the grain volume in the largest fragment of the strict intact-bond graph.
    fn largest_fragment_ratio_now(&self) -> f64 {
        self.fragment_volume_ratios(false)
            .into_iter()
            .fold(0.0, f64::max)
    }

    /// Number of primary fragments of the loose intact-bond graph.
    fn loose_primary_fragments_now(&self) -> usize {
        self.fragment_volume_ratios(true)
            .into_iter()
            .filter(|&r| r >= self.p.primary_fragment_ratio)
            .count()
    }

    /// Closure at which the drop below `drop_fraction` of the peak was seen.
    pub fn drop_closure_m(&self) -> Option<f64> {
        self.monitor.drop_closure_m
    }

    /// Quasi-static figures before the peak (see [`QuasiStatic`]), from the monitor's samples
    /// (one per filter window of closure), not from the output rows.
    pub fn quasi_static(&self) -> QuasiStatic {
        let mut q = QuasiStatic::default();
        for r in self
            .monitor
            .samples
            .iter()
            .filter(|r| r.step <= self.monitor.peak_step)
        {
            let mean = 0.5 * (r.force_top_n + r.force_bottom_n);
            if mean < 0.2 * self.monitor.peak_force_n || mean <= 0.0 {
                continue;
            }
            q.max_force_mismatch = q
                .max_force_mismatch
                .max((r.force_top_n - r.force_bottom_n).abs() / mean);
            if r.strain_j > 0.0 {
                q.max_kinetic_strain_ratio =
                    q.max_kinetic_strain_ratio.max(r.kinetic_j / r.strain_j);
            }
        }
        q
    }
}
