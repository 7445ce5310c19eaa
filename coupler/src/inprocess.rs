//! A coupled scene run in one process: the solvers linked directly, in the protocol's step order
//! (docs/protocol.md), with no transport. It measures what co-simulation costs (the benchmark
//! compares it with `coupler run`) and gives tests the fluid's state next to the grains'. The
//! step is the same arithmetic as the three processes', so both give bit-identical states.

use crate::drive::Outcome;
use crate::scene::CoupledScene;
use fluid::participant::FluidParticipant;
use granular::participant::GranularParticipant;
use schemas::participant::{Input, Outbox, Participant, Phase};
use schemas::protocol::{Command, DiskForce, DiskState, Role, COMMAND_START, COMMAND_STEP};
use std::path::Path;
use std::time::Instant;

/// Wall seconds and work of the stages of the coupled steps so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stages {
    /// Fluid steps (assembly, factorisation, solves), predictor–corrector re-solves included.
    pub fluid: f64,
    /// Porosity from the disks and forces on them.
    pub coupling: f64,
    /// Granular steps, the prediction included, and of them the prediction.
    pub grains: f64,
    pub prediction: f64,
    /// Of `fluid`: Jacobian and residual assembly, sparse LU, triangular solves.
    pub assembly: f64,
    pub factorisation: f64,
    pub triangular: f64,
    /// Fluid solves (two per step with the predictor–corrector), their Newton iterations and
    /// fresh Jacobians of them, and the granular sub-steps of the final advances (not of the
    /// predictions).
    pub fluid_solves: u64,
    pub newton_iterations: u64,
    pub jacobians: u64,
    pub substeps: u64,
    /// Of those sub-steps, the ones accepted without a converged contact solve.
    pub unconverged_substeps: u64,
}

impl Stages {
    fn add_fluid(&mut self, f: &fluid::coupling::step::FluidStep, seconds: f64) {
        self.coupling += f.coupling_seconds;
        self.fluid += seconds - f.coupling_seconds;
        self.assembly += f.report.assembly_seconds;
        self.factorisation += f.report.factorisation_seconds;
        self.triangular += f.report.solve_seconds;
        self.fluid_solves += 1;
        self.newton_iterations += f.report.newton_iterations as u64;
        self.jacobians += f.report.jacobians as u64;
    }
}

/// The two solvers of a scene, side by side, each with the outbox of its last phase.
pub struct Coupled {
    pub grains: GranularParticipant,
    pub fluid: Option<FluidParticipant>,
    grains_out: Outbox,
    fluid_out: Outbox,
    pub stages: Stages,
    pub steps: u64,
    flags: u32,
    alpha: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum InProcessError {
    #[error(transparent)]
    Granular(#[from] granular::run::RunError),
    #[error(transparent)]
    Fluid(#[from] fluid::participant::FluidError),
}

impl Coupled {
    /// Prepares the grains (files into `out/granular`, VTK into `out/vtk`) and, for an immersed
    /// scene, the fluid (`out/fluid`), then runs the start phases: the fluid takes the porosity
    /// of the initial grains.
    pub fn initialize(scene: &CoupledScene, out: &Path) -> Result<Self, InProcessError> {
        let c = &scene.coupling;
        let grains = GranularParticipant::initialize_coupled(&scene.grains, &out.join("granular"), out, c.volume_scale)?;
        let fluid = scene.flow.as_ref().map(|flow| FluidParticipant::new(flow, c.settings, &out.join("fluid"), out)).transpose()?;
        let flags = scene.step_flags();
        let mut coupled = Self { grains, fluid, grains_out: Outbox::default(), fluid_out: Outbox::default(), stages: Stages::default(), steps: 0, flags, alpha: c.alpha };
        let start = Command { kind: COMMAND_START, flags, alpha: c.alpha, ..Command::default() };
        for phase in Phase::START {
            coupled.phase(phase, &start)?;
        }
        Ok(coupled)
    }

    /// One coupled step of `dt`: the phases of [`Phase::of_step`], each fed with the outbox of
    /// the phase before it.
    pub fn step(&mut self, dt: f64) -> Result<(), InProcessError> {
        let command = Command { kind: COMMAND_STEP, step: self.steps, time: self.grains.world.time, dt, flags: self.flags, alpha: self.alpha, ..Command::default() };
        for phase in Phase::of_step(self.flags) {
            self.phase(phase, &command)?;
        }
        self.steps += 1;
        Ok(())
    }

    /// Runs `phase` on its solver (a fluid phase of a dry scene does nothing) and times it.
    fn phase(&mut self, phase: Phase, command: &Command) -> Result<(), InProcessError> {
        let started = Instant::now();
        match phase.role() {
            Role::Fluid => {
                let Some(fluid) = self.fluid.as_mut() else { return Ok(()) };
                let input = match &self.grains_out.particles {
                    Some(h) if phase.input(command.step, command.flags).is_some() => Input::Particles(h, &self.grains_out.disks),
                    _ => Input::None,
                };
                self.fluid_out.clear();
                fluid.advance(phase, command, input, &mut self.fluid_out)?;
                if phase != Phase::FluidStart {
                    self.stages.add_fluid(&fluid.last, started.elapsed().as_secs_f64());
                }
            }
            _ => {
                let input = match &self.fluid_out.forces {
                    Some(h) if phase.input(command.step, command.flags).is_some() => Input::Forces(h, &self.fluid_out.disk_forces),
                    _ => Input::None,
                };
                self.grains_out.clear();
                self.grains.advance(phase, command, input, &mut self.grains_out)?;
                let seconds = started.elapsed().as_secs_f64();
                match phase {
                    Phase::Predict => {
                        self.stages.grains += seconds;
                        self.stages.prediction += seconds;
                    }
                    Phase::Advance => {
                        self.stages.grains += seconds;
                        let h = self.grains_out.particles.expect("the advance publishes particles");
                        self.stages.substeps += u64::from(h.substeps);
                        self.stages.unconverged_substeps += u64::from(h.unconverged);
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }

    /// The disks after the last step (or at the start).
    pub fn disks(&self) -> &[DiskState] {
        &self.grains_out.disks
    }

    /// The final forces of the last step on the disks (empty for a dry scene).
    pub fn forces(&self) -> &[DiskForce] {
        &self.fluid_out.disk_forces
    }
}

/// Runs `scene` in this process until the grains rest or time runs out (granular VTK frames at
/// the start and the end only; the granular summary into `out/granular`), calling `on_step`
/// after every step.
pub fn run_in_process(scene: &CoupledScene, out: &Path, mut on_step: impl FnMut(&Coupled)) -> Result<(Outcome, Coupled), InProcessError> {
    let started = Instant::now();
    let mut coupled = Coupled::initialize(scene, out)?;
    let c = &scene.coupling;
    let criterion = scene.rest_criterion();
    let rest = loop {
        let w = &coupled.grains.world;
        if let Some(rest) = criterion.stop(w.time, w.specific_kinetic_energy()) {
            break rest;
        }
        coupled.step(c.dt)?;
        on_step(&coupled);
    };
    let status = if rest { "rest" } else { "max_time" };
    coupled.grains.finalize(status, None)?;
    if let Some(fluid) = coupled.fluid.as_mut() {
        fluid.finalize(status, None)?;
    }
    let s = &coupled.stages;
    let outcome = Outcome {
        run: "in-process".into(),
        status: status.into(),
        steps: coupled.steps,
        time: coupled.grains.world.time,
        wall_seconds: started.elapsed().as_secs_f64(),
        fluid_seconds: s.fluid + s.coupling,
        grain_seconds: s.grains,
        substeps: coupled.stages.substeps,
        unconverged_substeps: coupled.stages.unconverged_substeps,
        turnaround_seconds: 0.0,
        placement: None,
    };
    Ok((outcome, coupled))
}
