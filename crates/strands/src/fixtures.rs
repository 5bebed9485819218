//! Test support: locating the shared third-party fixtures (`../shared/fixtures` beside the
//! project, or `$HAIRTOOL_FIXTURES`). Every crate's tests use this one lookup.

use std::path::{Path, PathBuf};

/// The shared fixtures folder: `$HAIRTOOL_FIXTURES`, else `../shared/fixtures` beside the
/// project root.
pub fn fixtures_dir() -> PathBuf {
    match std::env::var_os("HAIRTOOL_FIXTURES") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures"),
    }
}

/// The path of a fixture, or `None` (with a printed notice) when it is missing. On CI
/// (`CI=true`) a missing fixture panics instead, so conformance tests cannot pass silently.
pub fn fixture(relative: &str) -> Option<PathBuf> {
    let path = fixtures_dir().join(relative);
    if path.is_file() {
        return Some(path);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("fixture {relative} is missing at {} (CI=true: conformance tests must not skip)", path.display());
    }
    eprintln!("notice: skipping, fixture {relative} not found at {}", path.display());
    None
}
