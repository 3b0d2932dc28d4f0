//! Shared by the fuzz targets: the readers take paths, so each input is written to a file of
//! this process (in /dev/shm where it exists: no disk wear) before it is read.

use std::path::PathBuf;

/// A per-process scratch folder, created (and the budget set) on the first call only.
pub fn scratch() -> PathBuf {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(make_scratch).clone()
}

fn make_scratch() -> PathBuf {
    let base = if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let d = base.join(format!("grainbreak-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("scratch folder");
    // A budget far below libFuzzer's 2 GB RSS limit: a header declaring more than this must
    // be refused with an error, never allocated (an allocation past the RSS limit is a crash).
    grainbreak_volume::budget::set_memory_limit(256 << 20);
    d
}

/// Write `data` to `name` in the scratch folder and return its path.
#[allow(dead_code)] // the slices target writes its own folder
pub fn file(name: &str, data: &[u8]) -> PathBuf {
    let p = scratch().join(name);
    std::fs::write(&p, data).expect("scratch write");
    p
}
