//! Stability at the extremes: the Stokes limit at very low Reynolds number and a high-Reynolds
//! cavity on a coarse mesh run without NaNs.

use fluid::solver::{Fluid, NewtonSettings};

#[path = "common/lid_driven.rs"]
mod lid_driven;

fn cavity(n: usize, eta: f64, advection: bool) -> Fluid {
    lid_driven::cavity(n, eta, advection, NewtonSettings { max_iterations: 10, tolerance: 1e-9, absolute: 1e-13, reuse: None })
}

fn finite(f: &Fluid) -> bool {
    f.x.iter().all(|v| v.is_finite())
}

#[test]
fn stokes_limit_at_very_low_reynolds_number() {
    // Re = 1e-6, advection off: one linear solve gives the Stokes cavity; its centre-line
    // velocity is symmetric about x = 0.5 (Stokes flow is reversible), to solver precision
    // relative to the lid speed (the mesh is symmetric under x → 1 − x).
    let mut f = cavity(32, 1e6, false);
    let report = f.advance(f64::INFINITY).unwrap();
    assert!(report.converged && finite(&f), "{report:?}");
    let (a, b) = (f.velocity_at([0.25, 0.75]).unwrap(), f.velocity_at([0.75, 0.75]).unwrap());
    assert!((a[0] - b[0]).abs() < 1e-6 && (a[1] + b[1]).abs() < 1e-6, "{a:?} vs {b:?}");
    let top = f.velocity_at([0.5, 0.95]).unwrap();
    assert!(top[0] > 0.3, "the lid must drive the flow: {top:?}");
}

#[test]
fn high_reynolds_cavity_on_a_coarse_mesh_stays_finite() {
    // Re = 1e4 on 16 × 16 (cell Péclet ≈ 300) and Re = 1000 on 8 × 8: time-accurate steps with
    // one Newton iteration each (the cheap setting) and the fully converged setting.
    for (n, re, iterations) in [(16, 1e4, 1), (16, 1e4, 10), (8, 1e3, 1)] {
        let mut f = cavity(n, 1.0 / re, true);
        f.newton.max_iterations = iterations;
        for step in 0..100 {
            f.advance(0.05).unwrap_or_else(|e| panic!("Re {re}, {n}², step {step}: {e}"));
            assert!(finite(&f), "Re {re}, {n}², step {step}");
        }
        let speed = (0..f.mesh.nodes.len()).map(|m| f.velocity(m)[0].hypot(f.velocity(m)[1])).fold(0.0, f64::max);
        assert!(speed <= 1.5, "Re {re}, {n}²: speeds up to {speed} with a lid at 1 m/s");
    }
}
