//! Where the real recordings are: the ones the project carries (`data/` in the repository,
//! CC BY 4.0, see `data/README.md`) and the ones it may only use where they are present (the
//! shared data folder of a development or CI machine: `$EXO_SHARED_DIR/data/`, or
//! `shared/data/` beside the checkout).

use std::path::PathBuf;

/// The repository's root (this crate lives in `tools/`).
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The folders searched, in order: the carried `data/`, then the shared data folder.
pub fn folders() -> Vec<PathBuf> {
    let mut v = vec![root().join("data")];
    if let Some(d) = std::env::var_os("EXO_SHARED_DIR") {
        v.push(PathBuf::from(d).join("data"));
    }
    v.push(root().join("../shared/data"));
    v.push(root().join("shared/data"));
    v
}

/// The recording `rel` (`imu-broad/02_undisturbed_slow_rotation_B.csv.gz`), wherever it is
/// first found; `None` when it is nowhere.
pub fn find(rel: &str) -> Option<PathBuf> {
    folders()
        .into_iter()
        .map(|d| d.join(rel))
        .find(|p| p.exists())
}

/// A recording the project carries: its path in `data/` (a test that cannot find one has a
/// broken checkout, so it fails with the path).
pub fn carried(rel: &str) -> PathBuf {
    let p = root().join("data").join(rel);
    assert!(p.exists(), "{} is missing from the checkout", p.display());
    p
}
