//! Errors in scene files and the packings they name.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: cannot read the scene file: {source}", path = .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    /// Malformed TOML, unknown key, missing key or value of the wrong type.
    #[error("{path}: key `{key}`: {message}", path = .path.display())]
    Parse { path: PathBuf, key: String, message: String },
    /// A value of the right type outside its allowed range.
    #[error("{path}: key `{key}`: expected {expected}, found {found}", path = .path.display())]
    Invalid { path: PathBuf, key: String, expected: String, found: String },
    /// A packing file named by the scene is unreadable or inconsistent.
    #[error("{path}: {message}", path = .path.display())]
    Packing { path: PathBuf, message: String },
    /// The column cannot be prepared as described (for example, no room to place its grains).
    #[error("{path}: key `{key}`: {message}", path = .path.display())]
    Preparation { path: PathBuf, key: String, message: String },
}

impl SceneError {
    pub(crate) fn invalid(path: &std::path::Path, key: &str, expected: impl Into<String>, found: impl std::fmt::Display) -> Self {
        Self::Invalid { path: path.to_path_buf(), key: key.to_string(), expected: expected.into(), found: found.to_string() }
    }
}
