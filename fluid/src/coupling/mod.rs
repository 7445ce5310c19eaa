//! The fluid side of the fluid–grain coupling (docs/design.md §4), as a library for the fluid's
//! co-simulation adapter: porosity on the mesh from the disks and their implicit drag on the
//! fluid before a fluid step ([`Coupling::porosity`], [`Coupling::prepare_drag`]), and
//! after it the force on every disk ([`Coupling::forces_on`]). No transport here: the adapter
//! moves [`DiskState`]s in and [`DiskForce`]s out.
//!
//! Order of one coupled step on the fluid side: `porosity(disks)` into the fluid's φ (with φⁿ of
//! the real grains kept as its φ_old) → `prepare_drag(disks, dt)` → `fluid.advance(dt)` →
//! `forces_on(disks)`; [`step::CoupledFluid`] does exactly this, predictor–corrector included.

pub mod drag;
pub mod forces;
pub mod locator;
pub mod overlap;
pub mod porosity;
pub mod step;

use crate::mesh::Mesh;
use crate::solver::{Fluid, FluidError};
use drag::{DragExponent, DragLaw};
use locator::{Location, Locator};
use porosity::{Kernel, PorosityMethod, PorosityReport};
use schemas::protocol::{DiskForce, DiskState};
use serde::{Deserialize, Serialize};

/// Coupling options of a scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CouplingSettings {
    /// `"lumped"` (default) or `"exact"`.
    pub porosity: PorosityMethod,
    /// Nodal porosity is clamped to [min_porosity, 1] (default 0.2).
    pub min_porosity: f64,
    /// `"di_felice"` (default) or `{ fixed = 1.8 }`.
    pub drag_exponent: DragExponent,
}

impl Default for CouplingSettings {
    fn default() -> Self {
        Self { porosity: PorosityMethod::default(), min_porosity: 0.2, drag_exponent: DragExponent::default() }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CouplingError {
    #[error("disk {disk}: its centre ({}, {}) m is outside the fluid mesh", position[0], position[1])]
    Outside { disk: usize, position: [f64; 2] },
    #[error("disk {disk}: {field} is {value} (expected {expected})")]
    Invalid { disk: usize, field: &'static str, value: f64, expected: &'static str },
    #[error("{disks} disk states but {forces} force slots")]
    Count { disks: usize, forces: usize },
    #[error("triangle {element} has size √(2A) = {size} m, not larger than the largest disk diameter {diameter} m: the unresolved model needs elements larger than the grains")]
    Resolution { element: usize, size: f64, diameter: f64 },
    #[error(transparent)]
    Fluid(#[from] FluidError),
}

/// Totals of one force evaluation (N/m): Σ_p F_drag, Σ_p F_pressure (the fluid receives minus
/// their sum), and the largest particle Reynolds number ρ_f |u − u_f| d_p / η.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceReport {
    pub drag: [f64; 2],
    pub pressure: [f64; 2],
    pub max_reynolds: f64,
}

/// Set-up and work space of the coupling on one mesh.
pub struct Coupling {
    pub settings: CouplingSettings,
    locator: Locator,
    /// ∫N_i dΩ per node (m²).
    nodal_area: Vec<f64>,
    locations: Vec<Location>,
    kernel: Kernel,
    /// The disks' implicit drag of the current step.
    drags: Vec<forces::ImplicitDrag>,
    /// Centre, radius and volume of the disks `locations` and `kernel` were built for.
    spread_geometry: Vec<[f64; 4]>,
}

impl Coupling {
    /// Bucket grid and lumped nodal areas ∫N_i dΩ = Σ_{e ∋ i} A_e / 3 of `mesh`.
    pub fn new(mesh: &Mesh, settings: CouplingSettings) -> Self {
        let mut nodal_area = vec![0.0; mesh.nodes.len()];
        for (e, t) in mesh.triangles.iter().enumerate() {
            for &n in t {
                nodal_area[n as usize] += mesh.area(e) / 3.0;
            }
        }
        Self { settings, locator: Locator::new(mesh), nodal_area, locations: Vec::new(), kernel: Kernel::default(), drags: Vec::new(), spread_geometry: Vec::new() }
    }

    pub fn locator(&self) -> &Locator {
        &self.locator
    }

    pub fn nodal_area(&self) -> &[f64] {
        &self.nodal_area
    }

    /// Nodal porosity of `disks` into `phi` ([`porosity::nodal_porosity`] with the settings'
    /// method and clamp).
    pub fn porosity(&mut self, mesh: &Mesh, disks: &[DiskState], phi: &mut [f64]) -> Result<PorosityReport, CouplingError> {
        self.spread(mesh, disks)?;
        Ok(porosity::nodal_porosity(&self.kernel, disks, &self.nodal_area, self.settings.min_porosity, phi))
    }

    /// Before a fluid step of `dt`, with the step's porosity set: the implicit drag of every disk
    /// ([`forces::implicit_drag`]) from the fluid at the step's start (vⁿ, φⁿ), into `fluid.force` and `fluid.friction`
    /// ([`forces::drag_on_fluid`]). [`Coupling::forces_on`] after the step uses it.
    pub fn prepare_drag(&mut self, fluid: &mut Fluid, disks: &[DiskState], dt: f64) -> Result<(), CouplingError> {
        self.spread(&fluid.mesh, disks)?;
        let law = DragLaw { rho: fluid.physics.rho, eta: fluid.physics.eta, exponent: self.settings.drag_exponent };
        self.drags.clear();
        for (disk, location) in disks.iter().zip(&self.locations) {
            let at = forces::fluid_at(fluid, location, &fluid.phi_old);
            self.drags.push(forces::implicit_drag(disk, &at, &law, fluid.physics.gravity, dt));
        }
        forces::drag_on_fluid(&self.kernel, &self.drags, &self.nodal_area, &mut fluid.force, &mut fluid.friction);
        Ok(())
    }

    /// After the fluid step: the force on every disk into `forces`, F_drag = −γ_eff (a − u_f⁺)
    /// with the drag prepared before the step, and F_pressure = −V ∇p⁺ at the disk's centre.
    pub fn forces_on(&self, fluid: &Fluid, disks: &[DiskState], forces: &mut [DiskForce]) -> Result<ForceReport, CouplingError> {
        if disks.len() != forces.len() || self.drags.len() != disks.len() {
            return Err(CouplingError::Count { disks: disks.len(), forces: forces.len() });
        }
        let law = DragLaw { rho: fluid.physics.rho, eta: fluid.physics.eta, exponent: self.settings.drag_exponent };
        let mut report = ForceReport::default();
        for (p, (disk, location)) in disks.iter().zip(&self.locations).enumerate() {
            let at = forces::fluid_at(fluid, location, &fluid.phi);
            let u_f = forces::kernel_velocity(fluid, self.kernel.weights(p));
            let d = &self.drags[p];
            let force = DiskForce { drag: std::array::from_fn(|c| -d.gamma_eff * (d.target[c] - u_f[c])), pressure: at.pressure_gradient.map(|g| -disk.volume * g) };
            for c in 0..2 {
                report.drag[c] += force.drag[c];
                report.pressure[c] += force.pressure[c];
            }
            let slip = [disk.velocity[0] - u_f[0], disk.velocity[1] - u_f[1]];
            let slip = (slip[0] * slip[0] + slip[1] * slip[1]).sqrt();
            report.max_reynolds = report.max_reynolds.max(law.reynolds(slip, 2.0 * disk.radius));
            forces[p] = force;
        }
        Ok(report)
    }

    /// Checks and locates every disk, and builds the kernel of the settings' method.
    /// Locating and the kernel are skipped when the disks' geometry (centre, radius, volume) is
    /// the one of the last spread: porosity and drag of one solve share them.
    fn spread(&mut self, mesh: &Mesh, disks: &[DiskState]) -> Result<(), CouplingError> {
        for (p, disk) in disks.iter().enumerate() {
            check(p, disk)?;
        }
        let geometry = |d: &DiskState| [d.position[0], d.position[1], d.radius, d.volume];
        if self.spread_geometry.len() == disks.len() && self.spread_geometry.iter().zip(disks).all(|(g, d)| *g == geometry(d)) {
            return Ok(());
        }
        self.spread_geometry.clear();
        // Each disk is first looked for in the triangle it was in at the last spread.
        let hints: Vec<Option<usize>> = (0..disks.len()).map(|p| self.locations.get(p).map(|l| l.triangle)).collect();
        self.locations.clear();
        for (p, disk) in disks.iter().enumerate() {
            let location = self.locator.locate_near(disk.position, hints[p]).ok_or(CouplingError::Outside { disk: p, position: disk.position });
            match location {
                Ok(location) => self.locations.push(location),
                Err(e) => {
                    self.locations.clear();
                    return Err(e);
                }
            }
        }
        self.kernel.build(mesh, &self.locator, self.settings.porosity, disks, &self.locations);
        self.spread_geometry.extend(disks.iter().map(geometry));
        Ok(())
    }
}

/// Refuses a disk state the coupling cannot use: non-finite position or velocity, radius or
/// volume not positive and finite, inverse mass negative or not finite (0: immobile).
fn check(disk: usize, d: &DiskState) -> Result<(), CouplingError> {
    let finite = [("x", d.position[0]), ("y", d.position[1]), ("velocity x", d.velocity[0]), ("velocity y", d.velocity[1])];
    if let Some(&(field, value)) = finite.iter().find(|(_, v)| !v.is_finite()) {
        return Err(CouplingError::Invalid { disk, field, value, expected: "a finite value" });
    }
    let positive = [("radius", d.radius), ("volume", d.volume)];
    if let Some(&(field, value)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        return Err(CouplingError::Invalid { disk, field, value, expected: "a finite value > 0" });
    }
    if !(d.inverse_mass.is_finite() && d.inverse_mass >= 0.0) {
        return Err(CouplingError::Invalid { disk, field: "inverse mass", value: d.inverse_mass, expected: "a finite value ≥ 0, 0 for an immobile disk" });
    }
    Ok(())
}
