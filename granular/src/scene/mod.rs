//! Scene files (TOML): what a run simulates. Every key, its unit and its default is documented
//! in `examples/reference.toml`; [`Scene::load`] rejects unknown keys, missing keys and values out
//! of range with an error naming the file, the key path and what was expected.

mod build;
mod column;
mod error;
mod schema;

pub use build::{build_world, Prepared};
pub use column::{prepare_column, PreparationStage};
pub use error::{SceneError, SceneFileError};
pub use schema::*;

use std::path::{Path, PathBuf};

/// A scene as read from a file, validated, with every default filled in.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    pub scene: Scene,
    /// File the scene came from (relative paths inside it are resolved against its folder);
    /// `None` for a built-in scene.
    pub source: Option<PathBuf>,
}

impl LoadedScene {
    /// Reads, parses and validates a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::from(schemas::files::SceneFileError::Read { path: path.to_path_buf(), source }))?;
        let mut scene = Scene::parse(&text, path)?;
        if scene.name.is_none() {
            scene.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        scene.validate(path)?;
        Ok(Self { scene, source: Some(path.to_path_buf()) })
    }

    /// A scene given as text (a built-in scene), labelled `label` in error messages.
    pub fn from_text(text: &str, label: &str) -> Result<Self, SceneError> {
        let path = Path::new(label);
        let scene = Scene::parse(text, path)?;
        scene.validate(path)?;
        Ok(Self { scene, source: None })
    }

    /// Name of the scene (the file stem unless set in the file).
    pub fn name(&self) -> &str {
        self.scene.name.as_deref().unwrap_or("scene")
    }

    /// Path of a file named in the scene, relative to the scene file's folder.
    pub fn resolve(&self, file: &Path) -> PathBuf {
        match self.source.as_ref().and_then(|p| p.parent()) {
            Some(dir) if file.is_relative() => dir.join(file),
            _ => file.to_path_buf(),
        }
    }

    /// The scene with defaults filled, as TOML (written to `DIR/scene.toml`).
    pub fn resolved_toml(&self) -> String {
        toml::to_string_pretty(&self.scene).expect("a scene always serialises to TOML")
    }
}
