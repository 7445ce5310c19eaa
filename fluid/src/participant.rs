//! The fluid solver as a participant of a coupled run (docs/design.md §6): built from its scene
//! and the coupling settings, it takes the grains' particles and publishes porosity and forces
//! in the phases of [`schemas::participant::Phase`] (driven by the serve loop of the
//! `fluid couple` process or by the coupler's in-process driver), writes its VTK series and
//! its `summary.json`.

use crate::coupling::step::{CoupledFluid, FluidStep};
use crate::coupling::{Coupling, CouplingError, CouplingSettings};
use crate::output::summary::MeshFigures;
use crate::output::vtk::{VtkError, VtkSeries};
use crate::run::{summarise, write_file, RunError, Tally};
use crate::scene::{LoadedScene, SceneError};
use schemas::participant::{Input, Outbox, Participant, Phase, Ready};
use schemas::protocol::{Command, DiskState, ForcesHeader, PorosityHeader, Role, FLAG_PREDICTOR_CORRECTOR, PHASE_FINAL, PHASE_PREDICTED};
use schemas::timing::Timing;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum FluidError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Vtk(#[from] VtkError),
    #[error("step {step}: {source}")]
    Coupling { step: u64, source: CouplingError },
    #[error("{path}: {message}", path = .path.display())]
    Settings { path: PathBuf, message: String },
}

pub struct FluidParticipant {
    loaded: LoadedScene,
    pub core: CoupledFluid,
    vtk: VtkSeries,
    tally: Tally,
    mesh: MeshFigures,
    out: PathBuf,
    started: Instant,
    /// The grains at the start of step 0 (taken before it, see [`Phase::FluidStart`]).
    initial: Vec<DiskState>,
    /// Figures of the last fluid solve.
    pub last: FluidStep,
}

impl FluidParticipant {
    /// Builds the solver of `loaded` coupled with `settings`; writes `scene.toml` into `out`
    /// and the fluid series into `vtk_root/vtk`.
    pub fn new(loaded: &LoadedScene, settings: CouplingSettings, out: &Path, vtk_root: &Path) -> Result<Self, FluidError> {
        let started = Instant::now();
        let fluid = loaded.build()?;
        std::fs::create_dir_all(out).map_err(|source| RunError::Io { path: out.to_path_buf(), source })?;
        write_file(&out.join("scene.toml"), loaded.resolved_toml().as_bytes())?;
        let mesh = MeshFigures::of(&fluid);
        let coupling = Coupling::new(&fluid.mesh, settings);
        let core = CoupledFluid::new(fluid, coupling);
        let vtk = VtkSeries::create(vtk_root)?;
        Ok(Self { loaded: loaded.clone(), core, vtk, tally: Tally::default(), mesh, out: out.to_path_buf(), started, initial: Vec::new(), last: FluidStep::default() })
    }

    /// Counts one solve's figures.
    fn account(&mut self, figures: FluidStep) {
        self.tally.add(&figures.report);
        if !figures.report.converged {
            self.tally.unconverged += 1;
        }
        self.last = figures;
    }

    /// The porosity of the step and its forces (`phase`), from the last solve.
    fn publish_forces(&self, out: &mut Outbox, command: &Command, phase: u32) {
        let f = &self.last;
        out.forces = Some(ForcesHeader {
            step: command.step,
            time: command.time,
            phase,
            count: out.disk_forces.len() as u32,
            newton_iterations: f.report.newton_iterations as u32,
            converged: u32::from(f.report.converged),
            residual: f.report.final_residual,
            solid_volume: f.solid_volume,
            min_porosity: f.min_porosity,
        });
    }
}

impl Participant for FluidParticipant {
    type Error = FluidError;
    const ROLE: Role = Role::Fluid;

    fn ready(&self) -> Ready {
        Ready { disk_count: 0, node_count: self.mesh.nodes as u32, description: "grainflow fluid (P1-P1 VANS)".into() }
    }

    /// The initial grains (φ⁰, frame 0); the fluid step and f₀; the corrector's re-solve and
    /// α f₀ + (1 − α) f₁.
    fn advance(&mut self, phase: Phase, command: &Command, input: Input<'_>, out: &mut Outbox) -> Result<(), FluidError> {
        let step = command.step;
        let coupling = |source| FluidError::Coupling { step, source };
        let disks = match input {
            Input::Particles(_, disks) => disks,
            _ => &self.initial,
        };
        match phase {
            Phase::FluidStart => {
                self.initial = disks.to_vec();
                self.core.initialize(&self.initial).map_err(coupling)?;
                self.vtk.write_frame(&self.core.fluid)?;
            }
            Phase::Flow => {
                let corrector = command.flags & FLAG_PREDICTOR_CORRECTOR != 0;
                let figures = self.core.step(disks, command.dt, corrector, &mut out.disk_forces).map_err(coupling)?;
                self.account(figures);
                out.phi.clone_from(&self.core.fluid.phi);
                out.porosity = Some(PorosityHeader { step, time: command.time, count: out.phi.len() as u32, reserved: 0 });
                self.publish_forces(out, command, if corrector { PHASE_PREDICTED } else { PHASE_FINAL });
            }
            Phase::Correct => {
                let figures = self.core.correct(disks, command.dt, command.alpha, &mut out.disk_forces).map_err(coupling)?;
                self.account(figures);
                self.publish_forces(out, command, PHASE_FINAL);
            }
            Phase::GrainsStart | Phase::Predict | Phase::Advance => unreachable!("a granular phase"),
        }
        Ok(())
    }

    fn write_frame(&mut self) -> Result<(), FluidError> {
        Ok(self.vtk.write_frame(&self.core.fluid)?)
    }

    /// The last frame (unless one was written at this time, or the fluid never started), then
    /// `summary.json` in any case.
    fn finalize(&mut self, status: &str, timing: Option<Timing>) -> Result<(), FluidError> {
        let fluid = &self.core.fluid;
        let frame = if self.vtk.frames() > 0 && self.vtk.last_time() != Some(fluid.time) { self.vtk.write_frame(fluid).err() } else { None };
        let mut summary = summarise(&self.loaded, fluid, &self.tally, self.mesh, status.to_string(), self.vtk.frames(), self.started, None);
        summary.session = timing;
        let text = serde_json::to_string_pretty(&summary).expect("a summary always serialises");
        write_file(&self.out.join("summary.json"), text.as_bytes())?;
        frame.map_or(Ok(()), |e| Err(e.into()))
    }
}
