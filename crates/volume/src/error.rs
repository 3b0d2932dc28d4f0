//! The volume crate's error.

use std::path::PathBuf;

/// Everything that can go wrong reading, writing or building a volume. Messages name the file
/// and say what was expected, because users meet them on the command line.
#[derive(Debug, thiserror::Error)]
pub enum VolumeError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// A file that is not what its format says (truncated, malformed header, sizes that disagree).
    #[error("{path}: {msg}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// A valid file using a feature grainbreak does not read.
    #[error("{path}: unsupported: {msg}")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The feature it uses.
        msg: String,
    },
    /// A volume that breaks an invariant (shape, spacing, data length).
    #[error("invalid volume: {0}")]
    Invalid(String),
    /// A parameter outside its allowed values: which one, and why.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why its value is refused.
        reason: String,
    },
}

impl VolumeError {
    /// An [`VolumeError::InvalidParameter`].
    pub fn invalid(name: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidParameter {
            name,
            reason: reason.into(),
        }
    }
    /// An [`VolumeError::Io`] on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
    /// A [`VolumeError::Format`] on `path`.
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Self::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
    /// A [`VolumeError::Unsupported`] on `path`.
    pub fn unsupported(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Self::Unsupported {
            path: path.into(),
            msg: msg.into(),
        }
    }
}

/// Result of the volume crate.
pub type Result<T> = std::result::Result<T, VolumeError>;
