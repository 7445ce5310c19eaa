//! From a validated scene to a solver ready to step: mesh, boundary conditions resolved against
//! the mesh's boundary names, porosity field, physics and Newton settings.

use super::schema::DEFAULT_BACKFLOW;
use super::{BoundaryType, DefaultBoundary, LoadedScene, NewtonMode, SceneError};
use crate::boundary::{BoundaryCondition, Condition};
use crate::element::Properties;
use crate::mesh::{read_msh, rectangle, Mesh};
use crate::solver::{Fluid, NewtonSettings};

impl LoadedScene {
    /// The scene's mesh: the structured rectangle, or the gmsh file read.
    pub fn mesh(&self) -> Result<Mesh, SceneError> {
        let m = &self.scene.mesh;
        match (&m.rectangle, &m.file) {
            (Some(r), _) => Ok(rectangle(r.origin, r.width, r.height, r.nx, r.ny)),
            (None, Some(file)) => read_msh(&self.resolve(file)).map_err(|source| SceneError::Mesh { path: self.label.clone(), source: Box::new(source) }),
            (None, None) => Err(SceneError::invalid(&self.label, "mesh", "`rectangle` or `file`", "neither")),
        }
    }

    /// The boundary conditions in the order they are applied: those given by `default_boundary`
    /// first, then the `[[boundary]]` entries in file order (a node on two boundaries, such as a
    /// corner, takes the values of the later one).
    pub fn boundary_conditions(&self, mesh: &Mesh) -> Result<Vec<BoundaryCondition>, SceneError> {
        let scene = &self.scene;
        let mut named = vec![false; mesh.boundaries.len()];
        let mut given = Vec::new();
        for (i, b) in scene.boundaries.iter().enumerate() {
            let boundary = mesh.boundary(&b.name).ok_or_else(|| {
                let names: Vec<String> = mesh.boundaries.iter().map(|n| format!("{n:?}")).collect();
                let expected = if names.is_empty() { "a boundary of the mesh (it has no named boundary)".to_string() } else { format!("one of the mesh's boundaries {}", names.join(", ")) };
                SceneError::invalid(&self.label, &format!("boundary[{i}].name"), expected, format!("{:?}", b.name))
            })?;
            named[boundary as usize] = true;
            let condition = match b.kind {
                BoundaryType::Velocity => Condition::Velocity(b.value.unwrap_or_default()),
                BoundaryType::NoSlip => Condition::Velocity([0.0, 0.0]),
                BoundaryType::Parabolic => Condition::Parabolic { max: b.max_velocity.unwrap_or_default() },
                BoundaryType::Slip => Condition::Slip,
                BoundaryType::Open => Condition::Open { pressure: b.pressure.unwrap_or_default(), backflow: b.backflow.unwrap_or(DEFAULT_BACKFLOW) },
            };
            given.push(BoundaryCondition { boundary, condition });
        }
        let unnamed: Vec<u32> = (0..mesh.boundaries.len() as u32).filter(|&b| !named[b as usize]).collect();
        let mut conditions = Vec::new();
        match scene.default_boundary {
            Some(default) => {
                let condition = match default {
                    DefaultBoundary::NoSlip => Condition::Velocity([0.0, 0.0]),
                    DefaultBoundary::Slip => Condition::Slip,
                };
                conditions.extend(unnamed.iter().map(|&boundary| BoundaryCondition { boundary, condition: condition.clone() }));
            }
            None if !unnamed.is_empty() => {
                let names: Vec<String> = unnamed.iter().map(|&b| format!("{:?}", mesh.boundaries[b as usize])).collect();
                return Err(SceneError::invalid(
                    &self.label,
                    "boundary",
                    "a [[boundary]] entry for every boundary of the mesh, or default_boundary = \"no_slip\" at the top level",
                    format!("no entry for {}", names.join(", ")),
                ));
            }
            None => {}
        }
        conditions.extend(given);
        Ok(conditions)
    }

    /// Porosity per node: the uniform value or the file, then the regions in order.
    pub fn porosity(&self, mesh: &Mesh) -> Result<Vec<f64>, SceneError> {
        let p = &self.scene.porosity;
        let mut phi = match &p.file {
            Some(file) => read_porosity(&self.resolve(file), mesh.nodes.len()).map_err(|message| SceneError::PorosityFile { path: self.label.clone(), file: self.resolve(file), message })?,
            None => vec![p.value.unwrap_or(1.0); mesh.nodes.len()],
        };
        let (lo, hi) = mesh.nodes.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), x| ([lo[0].min(x[0]), lo[1].min(x[1])], [hi[0].max(x[0]), hi[1].max(x[1])]));
        let eps = 1e-9 * (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
        for r in &p.regions {
            let inside = |v: f64, [a, b]: [f64; 2]| v >= a - eps && v <= b + eps;
            for (x, phi) in mesh.nodes.iter().zip(phi.iter_mut()) {
                if inside(x[0], r.x) && inside(x[1], r.y) {
                    *phi = r.value;
                }
            }
        }
        Ok(phi)
    }

    /// Fluid properties (the step is not one of them: each advance is given its own).
    pub fn physics(&self) -> Properties {
        let s = &self.scene;
        Properties { rho: s.fluid.density, eta: s.fluid.viscosity, gravity: s.gravity, advection: s.fluid.advection, solid_pressure: false }
    }

    pub fn newton(&self) -> NewtonSettings {
        let n = &self.scene.newton;
        let (max_iterations, reuse) = match n.iterations {
            NewtonMode::One => (1, None),
            NewtonMode::Converge => (n.max_iterations, (n.jacobian_reuse > 0.0).then_some(n.jacobian_reuse)),
        };
        NewtonSettings { max_iterations, tolerance: n.tolerance, absolute: n.absolute_tolerance, reuse }
    }

    /// The solver set up on the scene's mesh with its boundary conditions and porosity, at rest.
    pub fn build(&self) -> Result<Fluid, SceneError> {
        let mesh = self.mesh()?;
        let conditions = self.boundary_conditions(&mesh)?;
        let phi = self.porosity(&mesh)?;
        let setup = |e: crate::solver::FluidError| SceneError::Setup { path: self.label.clone(), message: format!("cannot set up the fluid solver: {e}") };
        let mut fluid = Fluid::initialize(mesh, self.physics(), self.newton(), &conditions).map_err(setup)?;
        fluid.set_initial_porosity(&phi).map_err(setup)?;
        Ok(fluid)
    }
}

/// Reads a porosity file: one value per line in the mesh's node order; blank lines and lines
/// starting with `#` are skipped.
fn read_porosity(path: &std::path::Path, nodes: usize) -> Result<Vec<f64>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read the porosity file: {e}"))?;
    let mut phi = Vec::with_capacity(nodes);
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let value: f64 = line.parse().map_err(|_| format!("line {}: expected a porosity in (0, 1], found {line:?}", i + 1))?;
        if !(value > 0.0 && value <= 1.0) {
            return Err(format!("line {}: expected a porosity in (0, 1], found {value}", i + 1));
        }
        phi.push(value);
    }
    if phi.len() != nodes {
        return Err(format!("expected {nodes} values (one per mesh node), found {}", phi.len()));
    }
    Ok(phi)
}
