//! A coupled scene run in one process: the solvers linked directly, in the protocol's step order
//! (docs/protocol.md), with no transport. It measures what co-simulation costs (the benchmark
//! compares it with `coupler run`) and gives tests the fluid's state next to the grains'. The
//! step is the same arithmetic as the three processes', so both give bit-identical states.

use crate::drive::Outcome;
use crate::scene::CoupledScene;
use fluid::coupling::step::CoupledFluid;
use fluid::coupling::Coupling;
use granular::coupling::disk_states;
use granular::run::Participant;
use schemas::protocol::{DiskForce, DiskState};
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

/// The two solvers of a scene, side by side.
pub struct Coupled {
    pub grains: Participant,
    pub fluid: Option<CoupledFluid>,
    pub disks: Vec<DiskState>,
    pub forces: Vec<DiskForce>,
    pub stages: Stages,
    pub steps: u64,
    volume_scale: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum InProcessError {
    #[error(transparent)]
    Granular(#[from] granular::run::RunError),
    #[error(transparent)]
    FluidScene(#[from] fluid::scene::SceneError),
    #[error("step {step}: {source}")]
    Coupling { step: u64, source: fluid::coupling::CouplingError },
}

impl Coupled {
    /// Prepares the grains (files into `out`, VTK into `out/vtk`) and, for an immersed scene,
    /// the fluid with the porosity of the initial grains.
    pub fn initialize(scene: &CoupledScene, out: &Path) -> Result<Self, InProcessError> {
        let grains = Participant::initialize_coupled(&scene.grains, &out.join("granular"), out)?;
        let volume_scale = scene.coupling.volume_scale;
        let disks = disk_states(&grains.world, volume_scale);
        let fluid = match &scene.flow {
            Some(flow) => {
                let solver = flow.build()?;
                let coupling = Coupling::new(&solver.mesh, scene.coupling.settings);
                let mut fluid = CoupledFluid::new(solver, coupling);
                fluid.initialize(&disks).map_err(|source| InProcessError::Coupling { step: 0, source })?;
                Some(fluid)
            }
            None => None,
        };
        Ok(Self { grains, fluid, disks, forces: Vec::new(), stages: Stages::default(), steps: 0, volume_scale })
    }

    /// One coupled step of `dt`: fluid step and forces f₀; with the predictor–corrector, the
    /// grains' prediction and the fluid's correction; then the grains with the final forces.
    pub fn step(&mut self, dt: f64, predictor_corrector: bool, alpha: f64) -> Result<(), InProcessError> {
        let step = self.steps;
        let coupling = |source| InProcessError::Coupling { step, source };
        let mut forces = None;
        if let Some(fluid) = self.fluid.as_mut() {
            let started = Instant::now();
            let f = fluid.step(&self.disks, dt, predictor_corrector, &mut self.forces).map_err(coupling)?;
            self.stages.add_fluid(&f, started.elapsed().as_secs_f64());
            if predictor_corrector {
                let started = Instant::now();
                let predicted = self.grains.predict(&self.forces, dt, self.volume_scale)?;
                let seconds = started.elapsed().as_secs_f64();
                self.stages.grains += seconds;
                self.stages.prediction += seconds;
                let started = Instant::now();
                let f = fluid.correct(&predicted, dt, alpha, &mut self.forces).map_err(coupling)?;
                self.stages.add_fluid(&f, started.elapsed().as_secs_f64());
            }
            forces = Some(self.forces.as_slice());
        }
        let started = Instant::now();
        let figures = self.grains.advance_coupled(forces, dt)?;
        self.disks = disk_states(&self.grains.world, self.volume_scale);
        self.stages.grains += started.elapsed().as_secs_f64();
        self.stages.substeps += u64::from(figures.substeps);
        self.stages.unconverged_substeps += u64::from(figures.unconverged);
        self.steps += 1;
        Ok(())
    }
}

/// Runs `scene` in this process until the grains rest or time runs out (granular VTK frames at
/// the start and the end only; the granular summary into `out/granular`), calling `on_step`
/// after every step.
pub fn run_in_process(scene: &CoupledScene, out: &Path, mut on_step: impl FnMut(&Coupled)) -> Result<(Outcome, Coupled), InProcessError> {
    let started = Instant::now();
    let mut coupled = Coupled::initialize(scene, out)?;
    let (g, c) = (&scene.grains.scene.time, &scene.coupling);
    let criterion = g.rest_criterion();
    let pc = c.predictor_corrector;
    let rest = loop {
        let w = &coupled.grains.world;
        if let Some(rest) = criterion.stop(w.time, w.specific_kinetic_energy()) {
            break rest;
        }
        coupled.step(c.dt, pc, c.alpha)?;
        on_step(&coupled);
    };
    let status = if rest { "rest" } else { "max_time" };
    coupled.grains.finalize(status.to_string())?;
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
