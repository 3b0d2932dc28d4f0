//! Error type shared by every function of the crate.

/// Everything that can go wrong in segmentation or scoring. Bad input is reported, never
/// papered over: a wrong shape, a NaN, an absurd parameter each get their own message.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// The data slice does not hold `shape[0] * shape[1] * shape[2]` values.
    #[error("data holds {len} values but shape {shape:?} needs {expected}")]
    ShapeMismatch {
        /// Data length.
        len: usize,
        /// [nz, ny, nx].
        shape: [usize; 3],
        /// Voxels the shape needs.
        expected: usize,
    },
    /// At least one dimension is zero.
    #[error("empty volume (shape {0:?})")]
    Empty([usize; 3]),
    /// Two volumes that must be compared voxel by voxel have different shapes.
    #[error("volumes differ in shape: {a:?} vs {b:?}")]
    ShapeDiffers {
        /// Shape of the first.
        a: [usize; 3],
        /// Shape of the second.
        b: [usize; 3],
    },
    /// Voxel spacing must be finite and strictly positive on every axis.
    #[error("invalid voxel spacing {0:?}: every entry must be finite and > 0")]
    BadSpacing([f64; 3]),
    /// A parameter is outside its meaningful range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Why the value is refused.
        reason: String,
    },
    /// Float data contains NaN or an infinity, which has no place in a CT grey value.
    #[error("non-finite grey value ({value}) at voxel index {index}")]
    NonFinite {
        /// Position of the offending value.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// All voxels have the same grey value: no threshold can separate two phases.
    #[error("the volume is constant (every voxel = {0}): no threshold separates solid from pore; give a manual threshold")]
    Constant(f64),
    /// More objects than a u32 label can number.
    #[error("label overflow: more than {max} objects do not fit in u32 labels")]
    LabelOverflow {
        /// The largest representable.
        max: u64,
    },
    /// The volume has more voxels than the 32-bit voxel indices used by the sort-based
    /// algorithms (h-maxima) can address.
    #[error("volume of {0} voxels exceeds the 2^32 - 1 voxels supported by {1}")]
    TooLarge(usize, &'static str),
}

/// Crate-wide result alias.
pub type Result<T> = std::result::Result<T, SegmentError>;
