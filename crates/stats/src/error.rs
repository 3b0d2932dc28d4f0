//! The one error type of the statistics crate.

use std::path::PathBuf;

/// Everything that can go wrong in `grainbreak-stats`. Each variant says what was wrong
/// and where (file, column, data line, position), so that a researcher can fix the input.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// Not enough data for the requested estimate.
    #[error("{what}: need at least {needed} values, got {got}")]
    TooFewValues {
        /// What was being computed or read.
        what: &'static str,
        /// Values needed.
        needed: usize,
        /// Values given.
        got: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{what}: value #{index} is not a finite number ({value})")]
    NotFinite {
        /// What was being computed or read.
        what: &'static str,
        /// Position of the offending value.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A value that must be strictly positive (strength, diameter, force, x of a power law).
    #[error("{what}: value #{index} must be > 0, got {value}")]
    NotPositive {
        /// What was being computed or read.
        what: &'static str,
        /// Position of the offending value.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Two arrays that must pair up have different lengths.
    #[error("{what}: lengths differ ({left} vs {right})")]
    LengthMismatch {
        /// What was being computed or read.
        what: &'static str,
        /// Length of the first.
        left: usize,
        /// Length of the second.
        right: usize,
    },
    /// All values are identical: the Weibull modulus (or a slope) is unbounded/undefined.
    #[error("{what}: all values are equal ({value}), the fit is undefined")]
    Degenerate {
        /// What was being computed or read.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter outside its allowed range.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The offending value.
        value: String,
        /// Why the value is refused.
        reason: String,
    },
    /// An iterative solver failed to converge.
    #[error("{what} did not converge: {detail}")]
    NoConvergence {
        /// What was being computed or read.
        what: &'static str,
        /// What went wrong.
        detail: String,
    },
    /// A file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The CSV parser rejected the file (ragged rows, bad UTF-8, ...).
    #[error("{source_name}: malformed CSV: {detail}")]
    Csv {
        /// The file or stream.
        source_name: String,
        /// What went wrong.
        detail: String,
    },
    /// A requested column is not in the header.
    #[error("{source_name}: no column {column:?} (columns: {available})")]
    MissingColumn {
        /// The file or stream.
        source_name: String,
        /// The column.
        column: String,
        /// The columns there are.
        available: String,
    },
    /// A cell that must be a number is not.
    #[error("{source_name}: line {line}, column {column:?}: {value:?} is not a number")]
    NonNumeric {
        /// The file or stream.
        source_name: String,
        /// The column.
        column: String,
        /// Data line (1-based).
        line: u64,
        /// The offending value.
        value: String,
    },
    /// A force-displacement curve with no catastrophic drop, so no splitting peak.
    #[error("{test}: no splitting peak: {reason}")]
    NoPeak {
        /// The test's name.
        test: String,
        /// Why no peak qualifies.
        reason: String,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, StatsError>;

/// Checks that every value is finite and strictly positive; `what` names the quantity
/// in the error message (positions are 1-based, as a researcher counts rows).
pub(crate) fn check_positive(values: &[f64], what: &'static str) -> Result<()> {
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(StatsError::NotFinite {
                what,
                index: i + 1,
                value: v,
            });
        }
        if v <= 0.0 {
            return Err(StatsError::NotPositive {
                what,
                index: i + 1,
                value: v,
            });
        }
    }
    Ok(())
}

/// Checks that every value is finite.
pub(crate) fn check_finite(values: &[f64], what: &'static str) -> Result<()> {
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(StatsError::NotFinite {
                what,
                index: i + 1,
                value: v,
            });
        }
    }
    Ok(())
}
