//! Where tests and benchmarks find the shared real data (`../shared/data` beside the repository,
//! or `$TOPOSURFEL_DATA`). Tests that need it call [`data_dir`] and skip, saying so, when absent.

use std::path::PathBuf;

/// The shared data folder, if it exists.
pub fn data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("TOPOSURFEL_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    };
    dir.is_dir().then_some(dir)
}

/// A path inside the shared data folder, or `None` (with a note on stderr naming the test) when
/// the folder is missing, so the calling test can return early.
pub fn data_path(test: &str, relative: &str) -> Option<PathBuf> {
    match data_dir() {
        Some(d) => Some(d.join(relative)),
        None => {
            eprintln!("skipping {test}: shared data not found (set TOPOSURFEL_DATA)");
            None
        }
    }
}
