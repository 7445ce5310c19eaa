//! One coupled step on the fluid side (docs/design.md §4, §5.2), without transport: the same calls serve
//! the fluid process (`fluid couple`) and the coupler's in-process mode.
//!
//! [`CoupledFluid::step`]: porosity and implicit drag of the grains at tⁿ → fluid step → forces
//! f₀ on the grains. With the predictor–corrector the state before the step is kept, and
//! [`CoupledFluid::correct`] re-solves the step from it with the predicted grains (their
//! porosity and drag), evaluates f₁ on them, and returns f = α f₀ + (1 − α) f₁.

use super::{Coupling, CouplingError};
use crate::solver::{Fluid, FluidState, StepReport};
use schemas::protocol::{DiskForce, DiskState};

/// Figures of one fluid solve of a coupled step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FluidStep {
    pub report: StepReport,
    /// Σ_i (1 − φ_i) ∫N_i after the clamp (m²), and the smallest nodal porosity before it.
    pub solid_volume: f64,
    pub min_porosity: f64,
    pub clamped_nodes: usize,
    /// Wall seconds in the porosity and the force evaluation (the rest is the fluid step).
    pub coupling_seconds: f64,
}

pub struct CoupledFluid {
    pub fluid: Fluid,
    pub coupling: Coupling,
    /// State before the current step (predictor–corrector only).
    before: Option<FluidState>,
    /// f₀ of the current step.
    predicted: Vec<DiskForce>,
    /// Porosity of the actual grains at the current step's start, φⁿ: the corrector's φⁿ, and the
    /// next step's φ at its start (never a prediction's porosity).
    actual: Vec<f64>,
    scratch: Vec<f64>,
}

impl CoupledFluid {
    /// Couples `fluid`, which then takes the solid's share of the pressure gradient itself
    /// ([`crate::element::Properties::solid_pressure`]).
    pub fn new(mut fluid: Fluid, coupling: Coupling) -> Self {
        fluid.physics.solid_pressure = true;
        Self { fluid, coupling, before: None, predicted: Vec::new(), actual: Vec::new(), scratch: Vec::new() }
    }

    /// Sets the porosity of the initial grains as φ⁰ (no ∂φ/∂t in the first step) and the fluid
    /// at rest with its hydrostatic pressure ([`Fluid::set_hydrostatic`]). Refuses a
    /// mesh finer than the grains ([`check_resolution`]).
    pub fn initialize(&mut self, disks: &[DiskState]) -> Result<FluidStep, CouplingError> {
        check_resolution(&self.fluid.mesh, disks)?;
        self.fluid.set_hydrostatic();
        let mut phi = vec![1.0; self.fluid.mesh.nodes.len()];
        let report = self.coupling.porosity(&self.fluid.mesh, disks, &mut phi)?;
        self.fluid.set_initial_porosity(&phi)?;
        self.actual = phi;
        Ok(FluidStep { solid_volume: report.clamped_solid_volume, min_porosity: report.min_porosity, clamped_nodes: report.clamped_nodes, ..Default::default() })
    }

    /// The fluid step of length `dt` with the grains `disks` at its start; f₀ into `forces`.
    /// `keep` keeps the state before the step for [`CoupledFluid::correct`].
    pub fn step(&mut self, disks: &[DiskState], dt: f64, keep: bool, forces: &mut Vec<DiskForce>) -> Result<FluidStep, CouplingError> {
        self.before = keep.then(|| self.fluid.state());
        let figures = self.solve(disks, dt, forces, true)?;
        if keep {
            self.predicted.clone_from(forces);
        }
        Ok(figures)
    }

    /// The corrector: the step again from its start with the `predicted` grains (at tⁿ⁺¹), and
    /// f = α f₀ + (1 − α) f₁ into `forces`; the fluid keeps the corrected state.
    pub fn correct(&mut self, predicted: &[DiskState], dt: f64, alpha: f64, forces: &mut Vec<DiskForce>) -> Result<FluidStep, CouplingError> {
        let before = self.before.take().expect("correct() follows step(.., keep = true)");
        self.fluid.restore(&before);
        let figures = self.solve(predicted, dt, forces, false)?;
        for (f, f0) in forces.iter_mut().zip(&self.predicted) {
            for c in 0..2 {
                f.drag[c] = alpha * f0.drag[c] + (1.0 - alpha) * f.drag[c];
                f.pressure[c] = alpha * f0.pressure[c] + (1.0 - alpha) * f.pressure[c];
            }
        }
        Ok(figures)
    }

    /// Porosity and implicit drag of `disks` → fluid step → forces on `disks`. The step's
    /// porosity change is from φⁿ of the actual grains: φⁿ⁻¹ → φⁿ for a step at tⁿ (`start`),
    /// φⁿ → φⁿ⁺¹ of the predicted grains for the corrector.
    fn solve(&mut self, disks: &[DiskState], dt: f64, forces: &mut Vec<DiskForce>, start: bool) -> Result<FluidStep, CouplingError> {
        let started = std::time::Instant::now();
        let mut phi = std::mem::take(&mut self.scratch);
        phi.resize(self.fluid.mesh.nodes.len(), 1.0);
        let porosity = self.coupling.porosity(&self.fluid.mesh, disks, &mut phi);
        let porosity = porosity.and_then(|report| {
            self.fluid.set_porosity(&phi)?;
            self.fluid.phi_old.copy_from_slice(&self.actual);
            Ok(report)
        });
        if start && porosity.is_ok() {
            std::mem::swap(&mut self.actual, &mut phi);
        }
        self.scratch = phi;
        let porosity = porosity?;
        self.coupling.prepare_drag(&mut self.fluid, disks, dt)?;
        let mut coupling_seconds = started.elapsed().as_secs_f64();
        let report = self.fluid.advance(dt)?;
        let started = std::time::Instant::now();
        forces.resize(disks.len(), DiskForce::default());
        self.coupling.forces_on(&self.fluid, disks, forces)?;
        coupling_seconds += started.elapsed().as_secs_f64();
        Ok(FluidStep { report, solid_volume: porosity.clamped_solid_volume, min_porosity: porosity.min_porosity, clamped_nodes: porosity.clamped_nodes, coupling_seconds })
    }
}

/// The unresolved model averages over elements larger than the grains: every element's size
/// √(2 A_e) (the side of the square cell of a structured mesh) must exceed the largest disk
/// diameter, or porosity and drag lose their meaning (docs/design.md §3.1).
pub fn check_resolution(mesh: &crate::mesh::Mesh, disks: &[DiskState]) -> Result<(), CouplingError> {
    let diameter = disks.iter().map(|d| 2.0 * d.radius).fold(0.0, f64::max);
    let smallest = (0..mesh.triangles.len()).map(|e| (e, (2.0 * mesh.area(e)).sqrt())).min_by(|a, b| a.1.total_cmp(&b.1));
    match smallest {
        Some((element, size)) if size <= diameter => Err(CouplingError::Resolution { element, size, diameter }),
        _ => Ok(()),
    }
}
