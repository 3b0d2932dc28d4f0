//! Progress of a study: indicatif bars per stage and the caller's [`Observer`].

use crate::error::StudyError;

/// Told each stage's name as it starts and each grain's crush as it ends (stage name,
/// fraction of the stage done); returning `false` stops the study at the next stage
/// boundary with [`StudyError::Interrupted`] (the Python package's Ctrl-C and progress).
pub type Observer = std::sync::Arc<dyn Fn(&str, Option<f64>) -> bool + Send + Sync>;

/// The study's progress display: a bar for the current stage above an overall bar of stages.
pub struct Progress {
    pub(crate) mp: indicatif::MultiProgress,
    pub(crate) overall: indicatif::ProgressBar,
    pub(crate) quiet: bool,
    pub(crate) observer: Option<Observer>,
    pub(crate) stopped: std::sync::atomic::AtomicBool,
}

fn style() -> indicatif::ProgressStyle {
    indicatif::ProgressStyle::with_template(
        "{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise} (eta {eta})",
    )
    .unwrap()
    .progress_chars("=> ")
}

impl Progress {
    /// `stages` is the number of stages the overall bar counts.
    pub fn new(quiet: bool, stages: u64) -> Progress {
        let mp = if quiet {
            indicatif::MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
        } else {
            indicatif::MultiProgress::new()
        };
        let overall = mp.add(indicatif::ProgressBar::new(stages));
        overall.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg:>10} [{bar:40}] stage {pos}/{len} {elapsed_precise}",
            )
            .unwrap()
            .progress_chars("##-"),
        );
        overall.set_message("study");
        Progress {
            mp,
            overall,
            quiet,
            observer: None,
            stopped: std::sync::atomic::AtomicBool::new(false),
        }
    }

    /// A bar for one stage of `len` steps, shown above the overall bar.
    pub fn stage(&self, len: u64, msg: &str) -> indicatif::ProgressBar {
        self.observe(msg, Some(0.0));
        if self.quiet {
            return indicatif::ProgressBar::hidden();
        }
        let pb = self
            .mp
            .insert_before(&self.overall, indicatif::ProgressBar::new(len));
        pb.set_style(style());
        pb.set_message(msg.to_string());
        pb
    }

    /// Tell the observer, remembering a stop request.
    pub fn observe(&self, stage: &str, fraction: Option<f64>) {
        if let Some(o) = &self.observer {
            if !self.stopped.load(std::sync::atomic::Ordering::Relaxed) && !o(stage, fraction) {
                self.stopped
                    .store(true, std::sync::atomic::Ordering::Relaxed);
            }
        }
    }

    /// Whether the observer asked to stop.
    pub fn is_stopped(&self) -> bool {
        self.stopped.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// One more stage finished; an error if the observer asked to stop.
    pub fn stage_done(&self) -> Result<(), StudyError> {
        self.overall.inc(1);
        self.observe("stage done", None);
        if self.stopped.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(StudyError::Interrupted(format!(
                "{} of {}",
                self.overall.position() + 1,
                self.overall.length().unwrap_or(0)
            )));
        }
        Ok(())
    }

    /// Clears the bars.
    pub fn finish(&self) {
        self.overall.finish_and_clear();
    }
}
