//! Fluid scene files (TOML): what a fluid-only run simulates. Every key, its unit and its default
//! is documented in `examples/fluid_reference.toml`; [`LoadedScene::load`] rejects unknown keys,
//! missing keys and values out of range with an error naming the file, the key path, what was
//! expected and what was found. [`LoadedScene::build`] then reads the mesh (and porosity file),
//! checks the boundary names against the mesh and sets up the solver.

mod build;
mod error;
mod schema;

pub use error::{SceneError, SceneFileError};
pub use schema::*;

use std::path::{Path, PathBuf};

/// A scene as read from a file, validated, with every default filled in.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    pub scene: Scene,
    /// File the scene came from (relative paths inside it are resolved against its folder);
    /// `None` for a scene given as text.
    pub source: Option<PathBuf>,
    /// How the scene is named in error messages: its path, or the label of a scene given as text.
    pub label: PathBuf,
}

impl LoadedScene {
    /// Reads, parses and validates a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::from(schemas::files::SceneFileError::Read { path: path.to_path_buf(), source }))?;
        let mut scene = Scene::parse(&text, path)?;
        if scene.name.is_none() {
            scene.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        scene.fill_defaults();
        scene.validate(path)?;
        Ok(Self { scene, source: Some(path.to_path_buf()), label: path.to_path_buf() })
    }

    /// A scene given as text, labelled `label` in error messages; relative file names in it are
    /// taken relative to the working directory.
    pub fn from_text(text: &str, label: &str) -> Result<Self, SceneError> {
        let path = Path::new(label);
        let mut scene = Scene::parse(text, path)?;
        scene.fill_defaults();
        scene.validate(path)?;
        Ok(Self { scene, source: None, label: path.to_path_buf() })
    }

    /// Name of the scene (the file stem unless set in the file).
    pub fn name(&self) -> &str {
        self.scene.name.as_deref().unwrap_or("fluid")
    }

    /// Path of a file named in the scene, relative to the scene file's folder.
    pub fn resolve(&self, file: &Path) -> PathBuf {
        match self.source.as_ref().and_then(|p| p.parent()) {
            Some(dir) if file.is_relative() => dir.join(file),
            _ => file.to_path_buf(),
        }
    }

    /// The scene with defaults filled, as TOML (written to `DIR/scene.toml`). The files it names
    /// are given as absolute paths, so that the resolved scene runs from any folder.
    pub fn resolved_toml(&self) -> String {
        let mut scene = self.scene.clone();
        let absolute = |file: &Path| {
            let file = self.resolve(file);
            std::path::absolute(&file).unwrap_or(file)
        };
        if let Some(file) = &mut scene.mesh.file {
            *file = absolute(file);
        }
        if let Some(file) = &mut scene.porosity.file {
            *file = absolute(file);
        }
        toml::to_string(&scene).expect("a scene always serialises to TOML")
    }
}
