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
    Corrupt { path: PathBuf, msg: String },
    /// The tensors read fine but do not form a SAM / MobileSAM state dict.
    #[error("checkpoint {path}: unknown layout: {msg}")]
    UnknownLayout { path: PathBuf, msg: String },
    /// The layout was recognised but a tensor is missing or has the wrong shape.
    #[error("checkpoint {path}: does not fit {variant}: {msg}")]
    Mismatch {
        path: PathBuf,
        variant: String,
        msg: String,
    },
    /// A parameter is outside its meaningful range.
    #[error("invalid parameter `{name}`: {reason}")]
    BadParam { name: &'static str, reason: String },
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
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
