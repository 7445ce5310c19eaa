//! The fluid process of a coupled run (`fluid couple`, docs/protocol.md): the
//! [`FluidParticipant`] built from its scene and coupling settings, then served by
//! [`schemas::serve`] until the coupler's FINISH.

use crate::coupling::CouplingSettings;
use crate::participant::{FluidError, FluidParticipant};
use crate::scene::LoadedScene;
use schemas::serve::{serve, ServeError};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Clone, Debug)]
pub struct CoupleOptions {
    pub run: String,
    pub scene: PathBuf,
    /// Coupling settings (TOML of [`CouplingSettings`]); `None`: the defaults.
    pub coupling: Option<PathBuf>,
    /// Folder of this solver's `scene.toml` and `summary.json`.
    pub out: PathBuf,
    /// Folder whose `vtk/` receives the fluid series.
    pub vtk_root: PathBuf,
    pub startup_timeout: Duration,
}

/// Reads the coupling settings file (unknown keys refused).
fn settings(path: Option<&Path>) -> Result<CouplingSettings, FluidError> {
    let Some(path) = path else { return Ok(CouplingSettings::default()) };
    let fail = |message: String| FluidError::Settings { path: path.to_path_buf(), message };
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
    toml::from_str(&text).map_err(|e| fail(e.to_string()))
}

/// Takes part in a coupled run until the coupler's FINISH; on a failure the coupler is told and
/// `summary.json` records it.
pub fn couple(options: &CoupleOptions) -> Result<(), ServeError> {
    let setup = || -> Result<FluidParticipant, FluidError> {
        let loaded = LoadedScene::load(&options.scene)?;
        if loaded.scene.time.dt.is_some() {
            let message = "key `time.dt`: a coupled fluid steps by the dt of the coupler's STEP commands (`[coupling] dt` of the coupled scene); remove it".into();
            return Err(FluidError::Settings { path: options.scene.clone(), message });
        }
        FluidParticipant::new(&loaded, settings(options.coupling.as_deref())?, &options.out, &options.vtk_root)
    };
    let mut fluid = setup().map_err(ServeError::solver)?;
    serve(&mut fluid, &options.run, options.startup_timeout)
}
