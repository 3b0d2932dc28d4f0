//! The memory budget for voxel data a reader or generator allocates.
//!
//! Invariant: no reader allocates a buffer for a declared size before [`check_voxels`] has
//! accepted it. A header can declare any size (a 2 KB NIfTI may say 32767^3 voxels); without the
//! check the process aborts with "memory allocation failed" instead of returning an error.
//! Uncompressed formats are also checked against the file's length (a declaration larger than
//! the file is a truncated or forged file whatever the budget); compressed payloads can only be
//! bounded by the budget.
//!
//! The default budget is three quarters of the machine's physical memory (Linux
//! `/proc/meminfo` `MemTotal`; 8 GiB where that cannot be read): a scan that needs more would
//! swap the machine to a standstill rather than fail cleanly. Programs set another with
//! [`set_memory_limit`] (the CLI's `--memory-limit`).

use crate::error::{Result, VolumeError};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// 0 means "not set": use [`default_memory_limit`].
static LIMIT: AtomicU64 = AtomicU64::new(0);

/// Set the budget in bytes for one volume's voxel data (process-wide). 0 restores the default.
pub fn set_memory_limit(bytes: u64) {
    LIMIT.store(bytes, Ordering::Relaxed);
}

/// The budget in effect, bytes.
pub fn memory_limit() -> u64 {
    match LIMIT.load(Ordering::Relaxed) {
        0 => default_memory_limit(),
        n => n,
    }
}

/// Three quarters of physical memory, or 8 GiB where it cannot be read.
pub fn default_memory_limit() -> u64 {
    physical_memory().map_or(8 << 30, |m| m / 4 * 3)
}

/// Read once per process: every reader (each slice of a folder) asks for the budget.
fn physical_memory() -> Option<u64> {
    static MEM: std::sync::OnceLock<Option<u64>> = std::sync::OnceLock::new();
    *MEM.get_or_init(read_physical_memory)
}

fn read_physical_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// Human-readable bytes (binary prefixes), for messages.
pub fn format_bytes(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut i = 0;
    while v >= 1024.0 && i + 1 < UNITS.len() {
        v /= 1024.0;
        i += 1;
    }
    if i == 0 {
        format!("{b} B")
    } else {
        format!("{v:.1} {}", UNITS[i])
    }
}

/// Parse a size such as `512MiB`, `4G`, `2.5GB`, `1000000` (bytes). Decimal (kB, MB, GB, TB)
/// and binary (KiB, MiB, GiB, TiB; K, M, G, T) prefixes; case-insensitive.
pub fn parse_bytes(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let x: f64 = num
        .parse()
        .map_err(|_| format!("`{s}` is not a size (examples: 512MiB, 4GiB, 2GB)"))?;
    let mult: f64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1.0,
        "kb" => 1e3,
        "mb" => 1e6,
        "gb" => 1e9,
        "tb" => 1e12,
        "k" | "kib" => 1024.0,
        "m" | "mib" => 1024.0 * 1024.0,
        "g" | "gib" => 1024.0 * 1024.0 * 1024.0,
        "t" | "tib" => 1024.0f64.powi(4),
        u => {
            return Err(format!(
                "unknown size unit `{u}` in `{s}` (use B, KiB, MiB, GiB, TiB, kB, MB, GB, TB)"
            ))
        }
    };
    let b = x * mult;
    if !(1.0..=1.0e18).contains(&b) {
        return Err(format!("size `{s}` is outside 1 B..1 EB"));
    }
    Ok(b as u64)
}

/// Bytes of `shape` voxels of `elem` bytes each, checked for overflow and against the budget.
/// `what` names the thing being read for the message ("NIfTI header", "TIFF stack").
pub(crate) fn check_voxels(path: &Path, shape: [usize; 3], elem: usize, what: &str) -> Result<u64> {
    let bytes = shape
        .iter()
        .try_fold(elem as u64, |a, &n| a.checked_mul(n as u64))
        .ok_or_else(|| {
            VolumeError::format(
                path,
                format!(
                    "{what} declares {}x{}x{} voxels of {elem} bytes: the size overflows 64 bits",
                    shape[0], shape[1], shape[2]
                ),
            )
        })?;
    let limit = memory_limit();
    if bytes > limit {
        return Err(VolumeError::format(
            path,
            format!(
                "{what} declares {}x{}x{} voxels ({}), more than the memory budget of {} \
                 (raise it with --memory-limit if the machine has the memory)",
                shape[0],
                shape[1],
                shape[2],
                format_bytes(bytes),
                format_bytes(limit)
            ),
        ));
    }
    Ok(bytes)
}

/// An uncompressed payload of `need` bytes starting at byte `offset` must lie inside a file of
/// `file_len` bytes.
pub(crate) fn check_in_file(
    path: &Path,
    offset: u64,
    need: u64,
    file_len: u64,
    what: &str,
) -> Result<()> {
    let end = offset.checked_add(need);
    if end.is_none_or(|e| e > file_len) {
        return Err(VolumeError::format(
            path,
            format!(
                "{what} declares {need} bytes of voxels from byte {offset}, but the file has only \
                 {file_len} bytes: truncated, or the header is wrong"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_in_both_prefix_systems() {
        assert_eq!(parse_bytes("512MiB").unwrap(), 512 << 20);
        assert_eq!(parse_bytes("4G").unwrap(), 4 << 30);
        assert_eq!(parse_bytes("2.5GB").unwrap(), 2_500_000_000);
        assert_eq!(parse_bytes("1000").unwrap(), 1000);
        assert!(parse_bytes("0").is_err());
        assert!(parse_bytes("12 parsecs").is_err());
        assert!(parse_bytes("nan").is_err());
        assert!(parse_bytes("1e30").is_err());
    }

    #[test]
    fn overflow_and_budget_are_errors() {
        let p = Path::new("x");
        let e = check_voxels(p, [1 << 32, 1 << 32, 8], 4, "test").unwrap_err();
        assert!(e.to_string().contains("overflows"), "{e}");
        let e = check_voxels(p, [100_000; 3], 1, "test").unwrap_err();
        assert!(e.to_string().contains("memory budget"), "{e}");
        assert_eq!(check_voxels(p, [2, 3, 4], 2, "test").unwrap(), 48);
        assert!(check_in_file(p, 352, 100, 452, "t").is_ok());
        assert!(check_in_file(p, 352, 101, 452, "t").is_err());
        assert!(check_in_file(p, u64::MAX, 1, 452, "t").is_err());
    }
}
