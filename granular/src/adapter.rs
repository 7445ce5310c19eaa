//! The granular process of a coupled run (`granular couple`, docs/protocol.md): the
//! [`GranularParticipant`] prepared from its scene, then served by [`schemas::serve`] until the
//! coupler's FINISH.

use crate::participant::GranularParticipant;
use crate::scene::LoadedScene;
use schemas::serve::{serve, ServeError};
use std::path::PathBuf;
use std::time::Duration;

/// Where and how to take part in run `run`.
#[derive(Clone, Debug)]
pub struct CoupleOptions {
    pub run: String,
    pub scene: PathBuf,
    /// Folder of `scene.toml`, `packing.json` and `summary.json`.
    pub out: PathBuf,
    /// Folder whose `vtk/` receives the particle series.
    pub vtk_root: PathBuf,
    /// Volume the fluid sees per disk, as a fraction of π r².
    pub volume_scale: f64,
    pub startup_timeout: Duration,
}

/// Takes part in a coupled run until the coupler's FINISH; on any failure the coupler is told
/// (FAILED with the reason) and `summary.json` records it.
pub fn couple(options: &CoupleOptions) -> Result<(), ServeError> {
    let loaded = LoadedScene::load(&options.scene).map_err(ServeError::solver)?;
    let mut grains = GranularParticipant::initialize_coupled(&loaded, &options.out, &options.vtk_root, options.volume_scale).map_err(ServeError::solver)?;
    serve(&mut grains, &options.run, options.startup_timeout)
}
