//! The granular solver as a participant of a run (docs/design.md §6): `initialize` (prepare or
//! load the column, open the gate, write frame 0) → `advance` per control or coupled step →
//! `finalize` (last frame, mobility, `summary.json`). A dry run ([`crate::run`]) drives it to
//! rest; in a coupled run the phases of [`schemas::participant::Phase`] drive it, through the
//! serve loop of the `granular couple` process or the coupler's in-process driver.

use crate::coupling::{disk_states, set_fluid_forces};
use crate::measure::Mobility;
use crate::output::packing::Packing;
use crate::output::summary::Summary;
use crate::output::vtk::VtkSeries;
use crate::pipeline::{SubstepForces, Warm, World};
use crate::run::{breakdown, link_gap, open_gate, snapshot, spinner, summarise, write_file, Initial, RunError};
use crate::scene::{build_world, LoadedScene, PreparationStage};
use schemas::participant::{Input, Outbox, Participant, Phase, Ready};
use schemas::protocol::{Command, DiskForce, DiskState, ParticlesHeader, Role, PHASE_FINAL, PHASE_PREDICTED};
use schemas::timing::Timing;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub struct GranularParticipant {
    pub loaded: LoadedScene,
    pub world: World,
    pub out: PathBuf,
    /// Volume the fluid sees per disk, as a fraction of π r² (coupled runs).
    pub volume_scale: f64,
    r_i: f64,
    initial: Initial,
    vtk: VtkSeries,
    pub steps: u64,
    preparation_seconds: f64,
    stages: Vec<PreparationStage>,
    started: Instant,
    /// Sub-step forces of this step's prediction ([`GranularParticipant::predict`]), empty
    /// without one: they warm-start the step's final advance.
    prediction: SubstepForces,
}

/// What one coupled step of the grains did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GrainStep {
    pub substeps: u32,
    /// Sub-steps accepted without a converged contact solve.
    pub unconverged: u32,
}

impl GranularParticipant {
    /// Prepares the scene's column (with a spinner unless `quiet`), writes `scene.toml` and
    /// `packing.json` into `out`, the walls and frame 0 into `vtk_root/vtk`, and opens the gate:
    /// t = 0 of the collapse.
    pub fn initialize(loaded: &LoadedScene, out: &Path, vtk_root: &Path, quiet: bool) -> Result<Self, RunError> {
        std::fs::create_dir_all(out).map_err(|source| RunError::Io { path: out.to_path_buf(), source })?;
        write_file(&out.join("scene.toml"), loaded.resolved_toml().as_bytes())?;
        let scene = &loaded.scene;
        let prep_bar = spinner(quiet);
        let prepared = build_world(loaded, &mut |stage, w| {
            prep_bar.set_message(format!("preparing: {stage} t = {:.3} s, {} contacts, KE/m = {:.2e} J/kg", w.time, w.contacts.len(), w.specific_kinetic_energy()));
            prep_bar.tick();
        })?;
        prep_bar.finish_and_clear();
        let mut world = prepared.world;
        Packing::from_world(&world).write(&out.join("packing.json")).map_err(|source| RunError::Io { path: out.join("packing.json"), source })?;
        world.time = 0.0;
        world.stats = Default::default();
        open_gate(&mut world, prepared.gate, scene.gate.lift_velocity);
        let initial = snapshot(&world, prepared.r_i, scene.output.histogram_bin);
        let mut vtk = VtkSeries::create(vtk_root)?;
        vtk.write_walls(&world)?;
        vtk.write_frame(&world)?;
        Ok(Self {
            loaded: loaded.clone(),
            world,
            out: out.to_path_buf(),
            volume_scale: 1.0,
            r_i: prepared.r_i,
            initial,
            vtk,
            steps: 0,
            preparation_seconds: prepared.preparation_seconds,
            stages: prepared.stages,
            started: Instant::now(),
            prediction: SubstepForces::default(),
        })
    }

    /// [`GranularParticipant::initialize`] for a coupled run, quietly: also finds the initial
    /// contacts, whose count the first disk states carry.
    pub fn initialize_coupled(loaded: &LoadedScene, out: &Path, vtk_root: &Path, volume_scale: f64) -> Result<Self, RunError> {
        let mut grains = Self::initialize(loaded, out, vtk_root, true)?;
        grains.volume_scale = volume_scale;
        grains.world.detect(0.0);
        Ok(grains)
    }

    /// One step of `dt` in the sub-steps of the rule of docs/design.md §2, with the external
    /// loads currently set on the world, warm-started from this step's prediction if there was
    /// one (which is then spent). A non-finite state is an error (the files so far stay valid).
    pub fn step(&mut self, dt: f64) -> Result<u32, RunError> {
        let n = self.world.advance_warm(dt, Warm::From(&self.prediction));
        self.prediction.clear();
        self.steps += 1;
        match breakdown(&self.world) {
            Some(reason) => Err(RunError::Diverged { time: self.world.time, reason, out: self.out.clone() }),
            None => Ok(n),
        }
    }

    /// One coupled step of `dt` with the fluid's `forces` held constant over its sub-steps
    /// (`None`: a dry step).
    pub fn advance_coupled(&mut self, forces: Option<&[DiskForce]>, dt: f64) -> Result<GrainStep, RunError> {
        match forces {
            Some(f) => set_fluid_forces(&mut self.world, f),
            None => self.world.external_force.clear(),
        }
        let unconverged = self.world.stats.unconverged;
        let substeps = self.step(dt)?;
        Ok(GrainStep { substeps, unconverged: (self.world.stats.unconverged - unconverged) as u32 })
    }

    /// The predictor of the predictor–corrector (docs/design.md §4): the disk states a copy of
    /// the world reaches after `dt` with `forces`; the world itself is left as it was, but the
    /// copy's sub-step contact forces are kept to warm-start the step's final advance.
    pub fn predict(&mut self, forces: &[DiskForce], dt: f64) -> Result<Vec<DiskState>, RunError> {
        let mut world = self.world.clone();
        set_fluid_forces(&mut world, forces);
        world.advance_warm(dt, Warm::Record(&mut self.prediction));
        match breakdown(&world) {
            Some(reason) => Err(RunError::Diverged { time: world.time, reason: format!("prediction: {reason}"), out: self.out.clone() }),
            None => Ok(disk_states(&world, self.volume_scale)),
        }
    }

    pub fn write_frame(&mut self) -> Result<(), RunError> {
        Ok(self.vtk.write_frame(&self.world)?)
    }

    /// Writes the last frame (unless one was written at this time) and `summary.json` (status:
    /// `rest`, `max_time`, `finished` or the failure; `session`: a coupled process's timing).
    pub fn finish(&mut self, status: String, session: Option<Timing>) -> Result<Summary, RunError> {
        let collapse_seconds = self.started.elapsed().as_secs_f64();
        if self.vtk.last_time() != Some(self.world.time) {
            self.vtk.write_frame(&self.world)?;
        }
        let mut summary = summarise(&self.loaded, &self.world, &self.initial, status, self.steps, self.preparation_seconds, collapse_seconds);
        summary.preparation = self.stages.clone();
        summary.session = session;
        summary.set_mobility(&Mobility::measure(&self.world, self.r_i, link_gap(&self.world)));
        let text = serde_json::to_string_pretty(&summary).expect("a summary always serialises");
        write_file(&self.out.join("summary.json"), text.as_bytes())?;
        Ok(summary)
    }

    /// The particles message of the current grains (`states` of them or of a prediction).
    fn publish(&self, out: &mut Outbox, step: u64, phase: u32, time: f64, states: Vec<DiskState>, figures: GrainStep) {
        out.particles = Some(ParticlesHeader {
            step,
            time,
            phase,
            count: states.len() as u32,
            kinetic_energy: self.world.specific_kinetic_energy(),
            substeps: figures.substeps,
            unconverged: figures.unconverged,
        });
        out.disks = states;
    }
}

impl Participant for GranularParticipant {
    type Error = RunError;
    const ROLE: Role = Role::Granular;

    fn ready(&self) -> Ready {
        Ready { disk_count: self.world.disks.len() as u32, node_count: 0, description: "grainflow granular (NSCD)".into() }
    }

    /// The initial grains; the prediction (a copy advanced with f₀, the world untouched); the
    /// step with the final forces held over its sub-steps.
    fn advance(&mut self, phase: Phase, command: &Command, input: Input<'_>, out: &mut Outbox) -> Result<(), RunError> {
        let forces = match input {
            Input::Forces(_, forces) => Some(forces),
            _ => None,
        };
        match phase {
            Phase::GrainsStart => {
                let states = disk_states(&self.world, self.volume_scale);
                self.publish(out, 0, PHASE_FINAL, self.world.time, states, GrainStep::default());
            }
            Phase::Predict => {
                let predicted = self.predict(forces.unwrap_or_default(), command.dt)?;
                self.publish(out, command.step + 1, PHASE_PREDICTED, command.time + command.dt, predicted, GrainStep::default());
            }
            Phase::Advance => {
                let figures = self.advance_coupled(forces, command.dt)?;
                let states = disk_states(&self.world, self.volume_scale);
                self.publish(out, command.step + 1, PHASE_FINAL, self.world.time, states, figures);
            }
            Phase::FluidStart | Phase::Flow | Phase::Correct => unreachable!("a fluid phase"),
        }
        Ok(())
    }

    fn write_frame(&mut self) -> Result<(), RunError> {
        GranularParticipant::write_frame(self)
    }

    fn finalize(&mut self, status: &str, timing: Option<Timing>) -> Result<(), RunError> {
        self.finish(status.to_string(), timing).map(drop)
    }
}
