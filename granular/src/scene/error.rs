//! Errors in scene files and the packings they name.

pub use schemas::files::SceneFileError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// Unreadable, malformed, or a value out of its range.
    #[error(transparent)]
    File(#[from] SceneFileError),
    /// A packing file named by the scene is unreadable or inconsistent.
    #[error("{path}: {message}", path = .path.display())]
    Packing { path: PathBuf, message: String },
    /// The column cannot be prepared as described (for example, no room to place its grains).
    #[error("{path}: key `{key}`: {message}", path = .path.display())]
    Preparation { path: PathBuf, key: String, message: String },
}

impl SceneError {
    pub(crate) fn invalid(path: &std::path::Path, key: &str, expected: impl Into<String>, found: impl std::fmt::Display) -> Self {
        SceneFileError::invalid(path, key, expected, found).into()
    }
}
