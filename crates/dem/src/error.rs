//! Errors of the crusher. Every bad input or failed run ends in one of these, never in a panic or
//! a silently wrong number.

use thiserror::Error;

/// Everything that can go wrong when building or running a crush.
#[derive(Debug, Error)]
pub enum DemError {
    /// The grain surface cannot be used (open, inverted, degenerate, non-finite ...).
    #[error("invalid grain geometry: {0}")]
    Geometry(String),
    /// A parameter is out of its physical range (negative modulus, absurd block count ...).
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why the value is refused.
        reason: String,
    },
    /// The block model failed one of its consistency checks (volume sum, shared faces).
    #[error("block model check failed: {0}")]
    Model(String),
    /// The simulation became unstable (non-finite state or energy blow-up).
    #[error("simulation unstable at step {step}: {reason}")]
    Unstable {
        /// The step it happened at.
        step: u64,
        /// What went unstable.
        reason: String,
    },
    /// Reading or writing a file.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The caller's progress callback asked the run to stop (e.g. Ctrl-C in Python).
    #[error("interrupted at step {step}")]
    Interrupted {
        /// The step it happened at.
        step: u64,
    },
    /// Parsing a configuration file.
    #[error("configuration: {0}")]
    Config(String),
}

impl DemError {
    pub(crate) fn param(name: &'static str, reason: impl Into<String>) -> Self {
        DemError::InvalidParameter {
            name,
            reason: reason.into(),
        }
    }
}
