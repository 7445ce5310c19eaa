//! Plane Poiseuille flow: the steady profile is the parabola and P1 velocity converges at
//! order 2 in L2.

use fluid::boundary::{BoundaryCondition, Condition};
use fluid::element::Properties;
use fluid::mesh::rectangle;
use fluid::solver::{Fluid, NewtonSettings};

const U_MAX: f64 = 1.0;

/// L2 error of u_x against 4 U y (1 − y) on a channel of length 2, height 1, at Re = ρ U H / η.
fn poiseuille(n: usize, rho: f64, eta: f64, advection: bool) -> (f64, Fluid) {
    let mesh = rectangle([0.0, 0.0], 2.0, 1.0, 2 * n, n);
    let bcs = [
        BoundaryCondition { boundary: 2, condition: Condition::Velocity([0.0, 0.0]) },
        BoundaryCondition { boundary: 3, condition: Condition::Velocity([0.0, 0.0]) },
        BoundaryCondition { boundary: 0, condition: Condition::Parabolic { max: U_MAX } },
        BoundaryCondition { boundary: 1, condition: Condition::Open { pressure: 0.0, backflow: 1.0 } },
    ];
    let physics = Properties { rho, eta, gravity: [0.0, 0.0], advection, solid_pressure: false };
    let newton = NewtonSettings { max_iterations: 20, tolerance: 1e-10, absolute: 1e-12, reuse: None };
    let mut f = Fluid::initialize(mesh, physics, newton, &bcs).unwrap();
    let report = f.advance(f64::INFINITY).unwrap();
    assert!(report.converged, "{report:?}");
    let mut err2 = 0.0;
    for (e, t) in f.mesh.triangles.iter().enumerate() {
        let a = f.mesh.area(e);
        // Edge-midpoint rule (exact for quadratics) on the error of the P1 interpolant.
        for k in 0..3 {
            let (i, j) = (t[k] as usize, t[(k + 1) % 3] as usize);
            let y = 0.5 * (f.mesh.nodes[i][1] + f.mesh.nodes[j][1]);
            let uh = 0.5 * (f.velocity(i)[0] + f.velocity(j)[0]);
            err2 += a / 3.0 * (uh - 4.0 * U_MAX * y * (1.0 - y)).powi(2);
        }
    }
    (err2.sqrt(), f)
}

#[test]
fn poiseuille_profile_and_second_order_convergence() {
    let errors: Vec<f64> = [8, 16, 32, 64].iter().map(|&n| poiseuille(n, 1.0, 0.1, true).0).collect();
    let order = (errors[2] / errors[3]).log2();
    eprintln!("errors {errors:?} order {order}");
    let (_, f) = poiseuille(8, 1.0, 0.1, true);
    // Pressure gradient of the exact solution: dp/dx = −8 η U / H².
    let (mut lo, mut hi) = (0, 0);
    for (n, x) in f.mesh.nodes.iter().enumerate() {
        if x[0] == 0.0 && (x[1] - 0.5).abs() < 1e-9 { lo = n; }
        if x[0] == 1.0 && (x[1] - 0.5).abs() < 1e-9 { hi = n; }
    }
    eprintln!("dp/dx {} expected {}", f.pressure(hi) - f.pressure(lo), -8.0 * 0.1 * U_MAX);
    assert!(order > 1.8, "order {order}");
}
