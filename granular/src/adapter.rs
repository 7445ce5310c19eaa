//! The granular solver as a participant of a coupled run (`granular couple`, docs/protocol.md):
//! the [`Participant`] core between the protocol's calls. Per step n, on the coupler's STEP:
//! with a fluid, wait for the forces of step n; if they are a prediction, advance a copy with
//! them and publish the predicted particles, then wait for the final forces; advance with them
//! and publish the particles of step n + 1 (the step's acknowledgement).

use crate::coupling::disk_states;
use crate::run::{Participant, RunError};
use crate::scene::LoadedScene;
use schemas::protocol::{Command, DiskForce, ForcesHeader, ParticlesHeader, Role, COMMAND_FINISH, COMMAND_STEP, FLAG_FLUID, FLAG_OUTPUT, PHASE_FINAL, PHASE_PREDICTED};
use schemas::session::{Session, SessionError};
use schemas::transport::Received;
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

#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
}

/// Takes part in a coupled run until the coupler's FINISH; on any failure the coupler is told
/// (FAILED with the reason) and `summary.json` records it.
pub fn couple(options: &CoupleOptions) -> Result<(), AdapterError> {
    let loaded = LoadedScene::load(&options.scene)?;
    let mut grains = Participant::initialize_coupled(&loaded, &options.out, &options.vtk_root)?;
    let disks = grains.world.disks.len() as u32;
    let session = match Session::connect(&options.run, Role::Granular, disks, 0, "grainflow granular (NSCD)", options.startup_timeout) {
        Ok(session) => session,
        Err(e) => {
            let _ = grains.finalize(format!("failed: {e}"));
            return Err(e.into());
        }
    };
    let mut adapter = Adapter { session, volume_scale: options.volume_scale, step: 0 };
    let outcome = adapter.serve(&mut grains);
    let status = match &outcome {
        Ok(()) => "finished".to_string(),
        Err(e) => format!("failed: {e}"),
    };
    if let Err(e) = &outcome {
        adapter.session.failed(adapter.step, &e.to_string());
    }
    grains.session = Some(adapter.session.timing());
    grains.finalize(status)?;
    if outcome.is_ok() {
        adapter.session.done(adapter.step, "finished")?;
    }
    outcome
}

struct Adapter {
    session: Session,
    volume_scale: f64,
    /// Steps completed.
    step: u64,
}

impl Adapter {
    /// Publishes the initial state, then answers commands until FINISH.
    fn serve(&mut self, grains: &mut Participant) -> Result<(), AdapterError> {
        self.publish(grains, PHASE_FINAL, grains.world.time, &disk_states(&grains.world, self.volume_scale), Default::default())?;
        loop {
            let command = self.session.next_command()?;
            match command.kind {
                COMMAND_FINISH => return Ok(()),
                COMMAND_STEP if command.step == self.step => self.advance(grains, &command)?,
                COMMAND_STEP => return Err(protocol(format!("STEP {} but {} steps are done", command.step, self.step))),
                kind => return Err(protocol(format!("unexpected command kind {kind} at step {}", self.step))),
            }
        }
    }

    /// One coupled step (see the module's documentation).
    fn advance(&mut self, grains: &mut Participant, command: &Command) -> Result<(), AdapterError> {
        let mut forces = None;
        if command.flags & FLAG_FLUID != 0 {
            let mut received = self.forces(grains)?;
            if received.header.phase == PHASE_PREDICTED {
                let predicted = grains.predict(&received.items, command.dt, self.volume_scale)?;
                self.publish(grains, PHASE_PREDICTED, command.time + command.dt, &predicted, Default::default())?;
                received = self.forces(grains)?;
                if received.header.phase != PHASE_FINAL {
                    return Err(protocol(format!("step {}: two predicted force messages in a row", command.step)));
                }
            }
            forces = Some(received.items);
        }
        let figures = grains.advance_coupled(forces.as_deref(), command.dt)?;
        if command.flags & FLAG_OUTPUT != 0 {
            grains.write_frame()?;
        }
        self.step += 1;
        let states = disk_states(&grains.world, self.volume_scale);
        self.publish(grains, PHASE_FINAL, grains.world.time, &states, figures)
    }

    /// The forces of the current step, checked against it and the disk count.
    fn forces(&self, grains: &Participant) -> Result<Received<ForcesHeader, DiskForce>, AdapterError> {
        let received = self.session.wait_for("forces", |link| link.receive_forces())?;
        let (h, disks) = (&received.header, grains.world.disks.len());
        if h.step != self.step || h.count as usize != disks || received.items.len() != disks {
            return Err(protocol(format!("forces of step {} for {} disks ({} sent), expected step {} for {disks}", h.step, h.count, received.items.len(), self.step)));
        }
        if let Some(i) = received.items.iter().position(|f| !(f.drag.iter().chain(&f.pressure).all(|v| v.is_finite()))) {
            return Err(protocol(format!("step {}: the force on disk {i} is not finite", h.step)));
        }
        Ok(received)
    }

    fn publish(&mut self, grains: &Participant, phase: u32, time: f64, states: &[schemas::protocol::DiskState], figures: crate::coupling::GrainStep) -> Result<(), AdapterError> {
        let header = ParticlesHeader {
            step: self.step + u64::from(phase == PHASE_PREDICTED),
            time,
            phase,
            count: states.len() as u32,
            kinetic_energy: grains.world.specific_kinetic_energy(),
            substeps: figures.substeps,
            unconverged: figures.unconverged,
        };
        self.session.link.send_particles(header, states).map_err(SessionError::from)?;
        Ok(())
    }
}

fn protocol(message: String) -> AdapterError {
    AdapterError::Session(SessionError::Protocol(message))
}
