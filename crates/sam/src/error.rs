//! Error type of the SAM crate: every failure names the file, tensor or parameter at fault.

use std::path::PathBuf;

/// What can go wrong loading a checkpoint or running the model.
#[derive(Debug, thiserror::Error)]
pub enum SamError {
    /// The checkpoint path does not exist.
    #[error("checkpoint {0}: file not found")]
    NotFound(PathBuf),
    /// The file exists but cannot be read as a checkpoint (truncated, corrupt, wrong format).
    #[error("checkpoint {path}: {msg}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The tensors read fine but do not form a SAM / MobileSAM state dict.
    #[error("checkpoint {path}: unknown layout: {msg}")]
    UnknownLayout {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The layout was recognised but a tensor is missing or has the wrong shape.
    #[error("checkpoint {path}: does not fit {variant}: {msg}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The detected variant.
        variant: String,
        /// What is wrong.
        msg: String,
    },
    /// A parameter is outside its meaningful range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why the value is refused.
        reason: String,
    },
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A tensor operation failed while running the network.
    #[error("model: {0}")]
    Candle(#[from] candle_core::Error),
    /// The AMG post-processing, label policy or stitching rejected its input.
    #[error(transparent)]
    Segment(#[from] grainbreak_segment::SegmentError),
}

/// Crate-wide result alias.
pub type Result<T> = std::result::Result<T, SamError>;

impl SamError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SamError::Io {
            path: path.into(),
            source,
        }
    }
}
