//! Errors in fluid scene files and in the files they name (mesh, porosity).

use crate::mesh::MeshError;
use std::path::{Path, PathBuf};

/// Why a scene could not be loaded or set up. Every message starts with the scene file and,
/// where there is one, the key path concerned.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: cannot read the scene file: {source}", path = .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    /// Malformed TOML, unknown key, missing key or value of the wrong type.
    #[error("{path}: key `{key}`: {message}", path = .path.display())]
    Parse { path: PathBuf, key: String, message: String },
    /// A value of the right type outside its allowed range, or keys that do not go together.
    #[error("{path}: key `{key}`: expected {expected}, found {found}", path = .path.display())]
    Invalid { path: PathBuf, key: String, expected: String, found: String },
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
        Self::Invalid { path: path.to_path_buf(), key: key.to_string(), expected: expected.into(), found: found.to_string() }
    }
}
