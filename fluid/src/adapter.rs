//! The fluid solver as a participant of a coupled run (`fluid couple`, docs/protocol.md): the
//! [`CoupledFluid`] core between the protocol's calls. Per step n, on the coupler's STEP: take
//! the particles of step n, solve the fluid step, publish the porosity and the forces (final, or
//! a prediction followed, once the predicted particles arrive, by the corrected final forces).

use crate::coupling::step::{CoupledFluid, FluidStep};
use crate::coupling::{Coupling, CouplingError, CouplingSettings};
use crate::output::summary::MeshFigures;
use crate::output::vtk::{VtkError, VtkSeries};
use crate::run::{summarise, write_file, RunError, Tally};
use crate::scene::{LoadedScene, SceneError};
use schemas::protocol::{Command, DiskForce, DiskState, ForcesHeader, ParticlesHeader, PorosityHeader, Role, COMMAND_FINISH, COMMAND_STEP, FLAG_OUTPUT, FLAG_PREDICTOR_CORRECTOR, PHASE_FINAL, PHASE_PREDICTED};
use schemas::session::{Session, SessionError};
use schemas::transport::Received;
use std::path::PathBuf;
use std::time::{Duration, Instant};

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

#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Vtk(#[from] VtkError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("step {step}: {source}")]
    Coupling { step: u64, source: CouplingError },
    #[error("{path}: {message}", path = .path.display())]
    Settings { path: PathBuf, message: String },
}

/// Reads the coupling settings file (unknown keys refused).
fn settings(path: Option<&PathBuf>) -> Result<CouplingSettings, AdapterError> {
    let Some(path) = path else { return Ok(CouplingSettings::default()) };
    let fail = |message: String| AdapterError::Settings { path: path.clone(), message };
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
    toml::from_str(&text).map_err(|e| fail(e.to_string()))
}

/// Takes part in a coupled run until the coupler's FINISH; on a failure the coupler is told and
/// `summary.json` records it.
pub fn couple(options: &CoupleOptions) -> Result<(), AdapterError> {
    let started = Instant::now();
    let loaded = LoadedScene::load(&options.scene)?;
    let settings = settings(options.coupling.as_ref())?;
    let fluid = loaded.build()?;
    std::fs::create_dir_all(&options.out).map_err(|source| RunError::Io { path: options.out.clone(), source })?;
    write_file(&options.out.join("scene.toml"), loaded.resolved_toml().as_bytes())?;
    let mesh = MeshFigures::of(&fluid);
    let coupling = Coupling::new(&fluid.mesh, settings);
    let summary = |fluid: &crate::solver::Fluid, tally: &Tally, status: String, frames: usize, session: Option<schemas::session::Timing>| {
        let mut summary = summarise(&loaded, fluid, tally, mesh, status, frames, started, None);
        summary.session = session;
        let text = serde_json::to_string_pretty(&summary).expect("a summary always serialises");
        write_file(&options.out.join("summary.json"), text.as_bytes())
    };
    let session = match Session::connect(&options.run, Role::Fluid, 0, mesh.nodes as u32, "grainflow fluid (P1-P1 VANS)", options.startup_timeout) {
        Ok(session) => session,
        Err(e) => {
            let _ = summary(&fluid, &Tally::default(), format!("failed: {e}"), 0, None);
            return Err(e.into());
        }
    };
    let mut adapter = Adapter { session, core: CoupledFluid::new(fluid, coupling), vtk: VtkSeries::create(&options.vtk_root)?, tally: Tally::default(), step: 0, forces: Vec::new() };
    let outcome = adapter.serve();
    let status = match &outcome {
        Ok(()) => "finished".to_string(),
        Err(e) => {
            adapter.session.failed(adapter.step, &e.to_string());
            format!("failed: {e}")
        }
    };
    let frame = if adapter.vtk.last_time() != Some(adapter.core.fluid.time) { adapter.vtk.write_frame(&adapter.core.fluid).err() } else { None };
    summary(&adapter.core.fluid, &adapter.tally, status, adapter.vtk.frames(), Some(adapter.session.timing()))?;
    outcome?;
    if let Some(e) = frame {
        return Err(e.into());
    }
    adapter.session.done(adapter.step, "finished")?;
    Ok(())
}

struct Adapter {
    session: Session,
    core: CoupledFluid,
    vtk: VtkSeries,
    tally: Tally,
    /// Steps completed.
    step: u64,
    forces: Vec<DiskForce>,
}

impl Adapter {
    /// Takes the initial particles (porosity φ⁰, frame 0), then answers commands until FINISH.
    fn serve(&mut self) -> Result<(), AdapterError> {
        let initial = self.particles(PHASE_FINAL)?;
        self.core.initialize(&initial.items).map_err(|source| AdapterError::Coupling { step: 0, source })?;
        self.vtk.write_frame(&self.core.fluid)?;
        let mut disks = initial.items;
        loop {
            let command = self.session.next_command()?;
            match command.kind {
                COMMAND_FINISH => return Ok(()),
                COMMAND_STEP if command.step == self.step => {
                    if self.step > 0 {
                        disks = self.particles(PHASE_FINAL)?.items;
                    }
                    self.advance(&command, &disks)?;
                }
                COMMAND_STEP => return Err(protocol(format!("STEP {} but {} steps are done", command.step, self.step))),
                kind => return Err(protocol(format!("unexpected command kind {kind} at step {}", self.step))),
            }
        }
    }

    /// One coupled step (see the module's documentation).
    fn advance(&mut self, command: &Command, disks: &[DiskState]) -> Result<(), AdapterError> {
        let corrector = command.flags & FLAG_PREDICTOR_CORRECTOR != 0;
        let step = command.step;
        let coupling = |source| AdapterError::Coupling { step, source };
        let figures = self.core.step(disks, command.dt, corrector, &mut self.forces).map_err(coupling)?;
        self.account(&figures);
        let phi = &self.core.fluid.phi;
        let header = PorosityHeader { step, time: command.time, count: phi.len() as u32, reserved: 0 };
        self.session.link.send_porosity(header, phi).map_err(SessionError::from)?;
        self.publish(command, if corrector { PHASE_PREDICTED } else { PHASE_FINAL }, &figures)?;
        if corrector {
            let predicted = self.particles(PHASE_PREDICTED)?;
            let figures = self.core.correct(&predicted.items, command.dt, command.alpha, &mut self.forces).map_err(coupling)?;
            self.account(&figures);
            self.publish(command, PHASE_FINAL, &figures)?;
        }
        self.step += 1;
        if command.flags & FLAG_OUTPUT != 0 {
            self.vtk.write_frame(&self.core.fluid)?;
        }
        Ok(())
    }

    fn account(&mut self, figures: &FluidStep) {
        self.tally.add(&figures.report);
        if !figures.report.converged {
            self.tally.unconverged += 1;
        }
    }

    fn publish(&mut self, command: &Command, phase: u32, f: &FluidStep) -> Result<(), AdapterError> {
        let header = ForcesHeader {
            step: command.step,
            time: command.time,
            phase,
            count: self.forces.len() as u32,
            newton_iterations: f.report.newton_iterations as u32,
            converged: u32::from(f.report.converged),
            residual: f.report.final_residual,
            solid_volume: f.solid_volume,
            min_porosity: f.min_porosity,
        };
        self.session.link.send_forces(header, &self.forces).map_err(SessionError::from)?;
        Ok(())
    }

    /// The particles of the current step (`PHASE_FINAL`: at its start; `PHASE_PREDICTED`: the
    /// prediction of its end), checked.
    fn particles(&self, phase: u32) -> Result<Received<ParticlesHeader, DiskState>, AdapterError> {
        let received = self.session.wait_for("particles", |link| link.receive_particles())?;
        let h = &received.header;
        let step = self.step + u64::from(phase == PHASE_PREDICTED);
        if h.step != step || h.phase != phase || h.count as usize != received.items.len() {
            return Err(protocol(format!(
                "particles of step {} phase {} with {} disks ({} sent), expected step {step} phase {phase}",
                h.step,
                h.phase,
                h.count,
                received.items.len()
            )));
        }
        Ok(received)
    }
}

fn protocol(message: String) -> AdapterError {
    AdapterError::Session(SessionError::Protocol(message))
}
