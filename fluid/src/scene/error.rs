//! Errors in fluid scene files and in the files they name (mesh, porosity).

use crate::mesh::MeshError;
pub use schemas::files::SceneFileError;
use std::path::{Path, PathBuf};

/// Why a scene could not be loaded or set up. Every message starts with the scene file and,
/// where there is one, the key path concerned.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// Unreadable, malformed, or a value out of its range.
    #[error(transparent)]
    File(#[from] SceneFileError),
    /// The mesh file named by `mesh.file` is missing or not a valid gmsh 4.1 mesh.
    #[error("{path}: key `mesh.file`: {source}", path = .path.display())]
    Mesh { path: PathBuf, source: Box<MeshError> },
    /// The porosity file named by `porosity.file` is missing or inconsistent with the mesh.
    #[error("{path}: key `porosity.file`: {file}: {message}", path = .path.display(), file = .file.display())]
    PorosityFile { path: PathBuf, file: PathBuf, message: String },
    /// The solver cannot be set up with the scene's mesh and boundary conditions.
    #[error("{path}: {message}", path = .path.display())]
    Setup { path: PathBuf, message: String },
}

impl SceneError {
    pub(crate) fn invalid(path: &Path, key: &str, expected: impl Into<String>, found: impl std::fmt::Display) -> Self {
        SceneFileError::invalid(path, key, expected, found).into()
    }
}
