//! Element types a volume can hold.

use std::fmt;

/// Element type of a volume. `U32` is for label volumes (0 = background).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    /// Unsigned 8-bit.
    U8,
    /// Unsigned 16-bit.
    U16,
    /// Unsigned 32-bit (labels).
    U32,
    /// 32-bit float.
    F32,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::U8 => 1,
            DType::U16 => 2,
            DType::U32 | DType::F32 => 4,
        }
    }
    /// Short name (`u8`, `u16`, `u32`, `f32`).
    pub fn name(self) -> &'static str {
        match self {
            DType::U8 => "u8",
            DType::U16 => "u16",
            DType::U32 => "u32",
            DType::F32 => "f32",
        }
    }
    /// Parses a short name or numpy's (`uint8`, `float32`, ...).
    pub fn parse(s: &str) -> Option<DType> {
        match s.to_ascii_lowercase().as_str() {
            "u8" | "uint8" => Some(DType::U8),
            "u16" | "uint16" => Some(DType::U16),
            "u32" | "uint32" => Some(DType::U32),
            "f32" | "float32" | "float" => Some(DType::F32),
            _ => None,
        }
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A voxel element: plain old data that converts to and from f64.
pub trait Voxel:
    bytemuck::Pod + Copy + Send + Sync + PartialOrd + Default + fmt::Debug + 'static
{
    /// The element type tag.
    const DTYPE: DType;
    /// Exact conversion to f64.
    fn to_f64(self) -> f64;
    /// Saturating, rounding conversion (NaN maps to 0 for integer types).
    fn from_f64(v: f64) -> Self;
    /// The value with its bytes reversed (reading the other byte order).
    fn swap_bytes(self) -> Self;
}

macro_rules! int_voxel {
    ($t:ty, $d:expr) => {
        impl Voxel for $t {
            const DTYPE: DType = $d;
            fn to_f64(self) -> f64 {
                self as f64
            }
            fn from_f64(v: f64) -> Self {
                // `as` saturates and maps NaN to 0.
                v.round() as $t
            }
            fn swap_bytes(self) -> Self {
                <$t>::swap_bytes(self)
            }
        }
    };
}
int_voxel!(u8, DType::U8);
int_voxel!(u16, DType::U16);
int_voxel!(u32, DType::U32);

impl Voxel for f32 {
    const DTYPE: DType = DType::F32;
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn swap_bytes(self) -> Self {
        f32::from_bits(self.to_bits().swap_bytes())
    }
}
