//! Modified Newton (a factorised Jacobian kept across iterations and steps) against Newton's
//! method on a time-accurate flow: the same states to the Newton tolerance, for far fewer
//! factorisations.

use fluid::solver::{Fluid, NewtonSettings};

#[path = "common/lid_driven.rs"]
mod lid_driven;

/// A 24 × 24 lid-driven cavity at Re = 400 started from rest (time-accurate, Δt = 0.02 s).
fn spin_up(reuse: Option<f64>) -> Fluid {
    let newton = NewtonSettings { max_iterations: 40, tolerance: 1e-10, absolute: 1e-14, reuse };
    lid_driven::cavity(24, 1.0 / 400.0, true, newton)
}

#[test]
fn modified_newton_gives_the_states_of_newtons_method() {
    let (mut newton, mut modified) = (spin_up(None), spin_up(Some(0.05)));
    let (mut newton_jacobians, mut modified_jacobians) = (0, 0);
    for step in 0..50 {
        let a = newton.advance(0.02).unwrap();
        let b = modified.advance(0.02).unwrap();
        assert!(a.converged && b.converged, "step {step}: {a:?} {b:?}");
        assert_eq!(a.jacobians, a.newton_iterations, "Newton's method factorises at every iteration");
        newton_jacobians += a.jacobians;
        modified_jacobians += b.jacobians;
        // Both iterations stop at ‖R‖ ≤ 1e-10 ‖R₀‖, R₀ the residual of the step's start
        // (the step's change of state): each state is within ~‖J⁻¹‖·1e-10‖R₀‖ ≈ 1e-10 of the
        // step's change of the exact solution of the discrete step, so their difference over
        // 50 steps stays far below 1e-7 of the lid speed (1 m/s) unless the kept Jacobian stops
        // short of the tolerance. Measured: at most 3.7e-12 m/s.
        let difference = newton.x.iter().zip(&modified.x).enumerate().filter(|(i, _)| i % 3 != 2).map(|(_, (p, q))| (p - q).abs()).fold(0.0, f64::max);
        assert!(difference < 1e-7, "step {step}: velocities differ by {difference:e} m/s");
    }
    // Newton's method factorises about 3 times per step; modified Newton refreshes its Jacobian
    // now and then (measured: 14 factorisations against 151; asserted: at least 5 times fewer).
    assert!(5 * modified_jacobians <= newton_jacobians, "{modified_jacobians} factorisations against {newton_jacobians}");
}

#[test]
fn a_new_time_step_forms_a_new_jacobian() {
    // The mass term ρ/Δt is part of J: a kept Jacobian of another Δt is not used.
    let mut f = spin_up(Some(0.05));
    assert!(f.advance(0.02).unwrap().jacobians >= 1, "the first step has no Jacobian to keep");
    // Spin up until a step converges on the kept Jacobian alone…
    let kept = (0..20).map(|_| f.advance(0.02).unwrap()).position(|r| r.converged && r.jacobians == 0);
    assert!(kept.is_some(), "no step of the spin-up kept its Jacobian");
    // … then change Δt.
    let report = f.advance(0.01).unwrap();
    assert!(report.converged && report.jacobians >= 1, "{report:?}");
}
