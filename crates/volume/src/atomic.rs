//! Atomic file output: a crash never leaves a half-written file that looks complete.

use crate::error::{Result, VolumeError};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Write `path` by streaming into a temporary file in the same directory, syncing it and
/// renaming it over `path`. The rename is atomic on POSIX file systems, so readers see either
/// the old file or the complete new one.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    write_atomic_seek(path, |w| write(w))
}

/// Like [`write_atomic`], for formats whose encoder needs to seek (TIFF).
pub fn write_atomic_seek<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<std::fs::File>) -> std::io::Result<()>,
{
    write_atomic_io(path, write).map_err(|e| VolumeError::io(path, e))
}

/// The one atomic writer of the workspace, with plain `std::io` errors so that every crate can
/// map them into its own error type. Invariants: the temporary file lies in the destination's
/// folder (a rename across file systems would not be atomic), it is synced before the rename
/// (a crash after the rename cannot leave an empty file), and it is removed on every error
/// path, the failed rename included.
pub fn write_atomic_io<F>(path: &Path, write: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<std::fs::File>) -> std::io::Result<()>,
{
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "output directory does not exist",
        ));
    }
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    let tmp = dir.join(tmp_name);
    let result = (|| -> std::io::Result<()> {
        let f = std::fs::File::create(&tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, f);
        write(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Atomically write a byte buffer or string.
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_no_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out.bin");
        let r = write_atomic(&p, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("simulated crash"))
        });
        assert!(r.is_err());
        assert!(!p.exists());
        assert_eq!(
            std::fs::read_dir(d.path()).unwrap().count(),
            0,
            "temp file left behind"
        );
    }

    #[test]
    fn failed_rename_leaves_no_temp_file() {
        // The destination is a non-empty folder: the rename fails after the data was written.
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("keep"), b"x").unwrap();
        assert!(write_atomic_io(&p, |w| w.write_all(b"data")).is_err());
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(
            names,
            vec![std::ffi::OsString::from("out")],
            "temp file left behind"
        );
    }

    #[test]
    fn replaces_existing_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out.txt");
        write_atomic_bytes(&p, b"old").unwrap();
        write_atomic_bytes(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }

    #[test]
    fn missing_directory_is_an_error() {
        let r = write_atomic_bytes(Path::new("/nonexistent-dir-xyz/out.txt"), b"x");
        assert!(r.unwrap_err().to_string().contains("does not exist"));
    }
}
