//! The study's error: a configuration error, a stage that failed (with the failing crate's
//! own error as its source, so that callers can tell a bad parameter from bad input), or a
//! stop asked for by the observer.

/// The source of a failed stage: a crate's typed error, or the study's own message.
pub type StageSource = Box<dyn std::error::Error + Send + Sync>;

/// Why a study stopped.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The configuration was refused.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// Stage `stage` failed; what failed is `source` (printed after the stage by `{:#}` and
    /// anyhow's chain).
    #[error("{stage}")]
    Stage {
        /// The stage's name.
        stage: &'static str,
        /// What failed.
        #[source]
        source: StageSource,
    },
    /// The observer given to [`crate::runner::run_study_observed`] asked the study to stop.
    #[error("interrupted before stage {0}")]
    Interrupted(String),
}

impl StudyError {
    /// The message of a failed stage without its name (`None` for the other variants).
    pub fn stage_message(&self) -> Option<String> {
        match self {
            StudyError::Stage { source, .. } => Some(source.to_string()),
            _ => None,
        }
    }
}

/// The error constructor of a named stage: `.map_err(stage("segment"))` keeps a typed error
/// as the source, `stage("plan")(message)` makes one from a message.
pub(crate) fn stage<E: Into<StageSource>>(stage: &'static str) -> impl Fn(E) -> StudyError {
    move |e| StudyError::Stage {
        stage,
        source: e.into(),
    }
}
