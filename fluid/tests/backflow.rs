//! Backflow stabilisation of open boundaries: a vortex sitting on an open boundary, with fluid
//! entering through one half of it and leaving through the other, must lose kinetic energy
//! (no force drives it). Without the stabilisation the inflowing kinetic energy is not
//! controlled, and the same vortex gains energy through the boundary.

use fluid::boundary::{BoundaryCondition, Condition};
use fluid::element::Properties;
use fluid::mesh::rectangle;
use fluid::solver::{Fluid, NewtonSettings};
use fluid::system::dof;

/// The unit box, open at the top (p = 0), no-slip elsewhere, water-like at Re ≈ 1000 on the vortex
/// scale, with the Gaussian vortex ψ = U a exp(−r²/a²) centred on the top boundary.
fn vortex_on_open_top(backflow: f64) -> Fluid {
    let (left, right, bottom, top) = (0, 1, 2, 3);
    let wall = Condition::Velocity([0.0, 0.0]);
    let bcs = [left, right, bottom].map(|boundary| BoundaryCondition { boundary, condition: wall.clone() });
    let mut bcs = bcs.to_vec();
    bcs.push(BoundaryCondition { boundary: top, condition: Condition::Open { pressure: 0.0, backflow } });
    let physics = Properties { rho: 1.0, eta: 1e-3, gravity: [0.0, 0.0], advection: true, solid_pressure: false };
    let mut f = Fluid::initialize(rectangle([0.0, 0.0], 1.0, 1.0, 24, 24), physics, NewtonSettings { max_iterations: 10, tolerance: 1e-10, absolute: 1e-13, reuse: None }, &bcs).unwrap();
    let (centre, a, speed) = ([0.5, 1.0], 0.2, 1.0);
    for m in 0..f.mesh.nodes.len() {
        let [x, y] = f.mesh.nodes[m];
        let (dx, dy) = (x - centre[0], y - centre[1]);
        let psi = speed * a * (-(dx * dx + dy * dy) / (a * a)).exp();
        // u = ∂ψ/∂y, v = −∂ψ/∂x: divergence-free; at the top u = 0 and v = 2 U dx/a e^(−dx²/a²).
        let on_wall = x == 0.0 || x == 1.0 || y == 0.0;
        if !on_wall {
            f.x[dof(m, 0)] = -2.0 * dy / (a * a) * psi;
            f.x[dof(m, 1)] = 2.0 * dx / (a * a) * psi;
        }
    }
    f
}

/// ½ ρ Σ_i |v_i|² ∫N_i (lumped).
fn kinetic_energy(f: &Fluid) -> f64 {
    let mut area = vec![0.0; f.mesh.nodes.len()];
    for (e, t) in f.mesh.triangles.iter().enumerate() {
        for &n in t {
            area[n as usize] += f.mesh.area(e) / 3.0;
        }
    }
    (0..f.mesh.nodes.len()).map(|m| 0.5 * f.physics.rho * area[m] * (f.velocity(m)[0].powi(2) + f.velocity(m)[1].powi(2))).sum()
}

/// Kinetic energy after each of `steps` steps.
fn energies(backflow: f64, steps: usize) -> Vec<f64> {
    let mut f = vortex_on_open_top(backflow);
    (0..steps)
        .map(|step| {
            let report = f.advance(0.02).unwrap_or_else(|e| panic!("β = {backflow}, step {step}: {e}"));
            assert!(report.converged, "β = {backflow}, step {step}: {report:?}");
            kinetic_energy(&f)
        })
        .collect()
}

#[test]
fn a_vortex_on_an_open_boundary_only_loses_energy() {
    // β = 1 (the default): the boundary removes at least the inflowing kinetic energy, viscosity
    // and the stabilisation dissipate, nothing drives the flow, so the energy must fall from step
    // to step. The first step projects the sampled field onto the discrete divergence-free space
    // and is not compared. Tolerance 1e-12 relative: Newton's round-off, not physics.
    let e = energies(1.0, 60);
    for (n, w) in e.windows(2).enumerate().skip(1) {
        assert!(w[1] <= w[0] * (1.0 + 1e-12), "β = 1: energy rose at step {}: {} → {}", n + 1, w[0], w[1]);
    }
    assert!(e[59] < e[1], "the vortex must decay: {} → {}", e[1], e[59]);
}

#[test]
fn without_the_stabilisation_the_same_vortex_gains_energy() {
    // β = 0 (plain do-nothing): the energy carried in by the backflow is not removed, and the
    // energy rises over some step (measured: by 6 % in one step; with β = ½ and 1 it falls by at
    // least 1.9 % per step); this is what makes the test above able to fail.
    let e = energies(0.0, 60);
    let rise = e.windows(2).skip(1).map(|w| w[1] / w[0] - 1.0).fold(f64::NEG_INFINITY, f64::max);
    assert!(rise > 1e-6, "β = 0: the largest rise of the energy over a step is only {rise:e}");
}
