//! Errors in coupled scene files. Every message starts with the scene file and the key path with
//! its section prefix (`grains.materials.grain_density`, `flow.mesh.rectangle`, `coupling.alpha`).

use schemas::files::SceneFileError;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CoupledSceneError {
    /// Unreadable, malformed, or a value out of its range or at odds with another section
    /// (gravity, mesh and box).
    #[error(transparent)]
    File(#[from] SceneFileError),
    /// A key of a sub-scene that the coupling owns (`flow.time`, `grains.time.dt`, …).
    #[error("{path}: key `{key}`: {message}", path = .path.display())]
    Owned { path: PathBuf, key: String, message: String },
    /// Any other error of the granular scene loader on `[grains]` (e.g. an unreadable packing).
    #[error("{path} [grains]: {source}", path = .path.display())]
    Grains { path: PathBuf, source: granular::scene::SceneError },
    /// Any other error of the fluid scene loader on `[flow]`.
    #[error("{path} [flow]: {source}", path = .path.display())]
    Flow { path: PathBuf, source: fluid::scene::SceneError },
    /// An error in a plain granular scene file, as the granular loader reports it.
    #[error(transparent)]
    Granular(#[from] granular::scene::SceneError),
}

impl CoupledSceneError {
    pub(crate) fn invalid(path: &Path, key: &str, expected: impl Into<String>, found: impl std::fmt::Display) -> Self {
        SceneFileError::invalid(path, key, expected, found).into()
    }

    pub(crate) fn parse(path: &Path, e: schemas::files::TomlError) -> Self {
        SceneFileError::parse(path, e).into()
    }

    /// A granular loader's error on the `[grains]` section of the envelope `path`: range errors
    /// get the key prefix `grains.`, the others are wrapped whole.
    pub(crate) fn in_grains(path: &Path, e: granular::scene::SceneError) -> Self {
        match e {
            granular::scene::SceneError::File(SceneFileError::Invalid { key, expected, found, .. }) => Self::invalid(path, &format!("grains.{key}"), expected, found),
            source => Self::Grains { path: path.to_path_buf(), source },
        }
    }

    /// A fluid loader's error on the `[flow]` section of the envelope `path`: range errors get
    /// the key prefix `flow.`, the others are wrapped whole.
    pub(crate) fn in_flow(path: &Path, e: fluid::scene::SceneError) -> Self {
        match e {
            fluid::scene::SceneError::File(SceneFileError::Invalid { key, expected, found, .. }) => Self::invalid(path, &format!("flow.{key}"), expected, found),
            source => Self::Flow { path: path.to_path_buf(), source },
        }
    }
}
