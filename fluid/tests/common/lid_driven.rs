//! The lid-driven cavity of the fluid tests and benchmark: the unit square on n × n cells, the lid
//! (boundary 3, the top) moving at 1 m/s along x, no-slip walls, ρ = 1, no gravity.

use fluid::boundary::{BoundaryCondition, Condition};
use fluid::element::Properties;
use fluid::mesh::rectangle;
use fluid::solver::{Fluid, NewtonSettings};

/// The cavity at rest with viscosity `eta` (Re = 1/η), advection on or off, solved by `newton`.
/// The lid's condition comes first, so that the walls after it take the corners.
pub fn cavity(n: usize, eta: f64, advection: bool, newton: NewtonSettings) -> Fluid {
    let bcs = [
        BoundaryCondition { boundary: 3, condition: Condition::Velocity([1.0, 0.0]) },
        BoundaryCondition { boundary: 0, condition: Condition::Velocity([0.0, 0.0]) },
        BoundaryCondition { boundary: 1, condition: Condition::Velocity([0.0, 0.0]) },
        BoundaryCondition { boundary: 2, condition: Condition::Velocity([0.0, 0.0]) },
    ];
    let physics = Properties { rho: 1.0, eta, gravity: [0.0, 0.0], advection, solid_pressure: false };
    Fluid::initialize(rectangle([0.0, 0.0], 1.0, 1.0, n, n), physics, newton, &bcs).unwrap()
}
