//! Porosity in the volume-averaged equations: uniform porosity, a porosity step, and a porosity
//! changing in time.

use fluid::boundary::{BoundaryCondition, Condition};
use fluid::element::Properties;
use fluid::mesh::{rectangle, Mesh};
use fluid::solver::{Fluid, NewtonSettings};

fn channel(mesh: Mesh, walls: Condition, inflow: Condition, eta: f64) -> Fluid {
    let bcs = [
        BoundaryCondition { boundary: 2, condition: walls.clone() },
        BoundaryCondition { boundary: 3, condition: walls },
        BoundaryCondition { boundary: 0, condition: inflow },
        BoundaryCondition { boundary: 1, condition: Condition::Open { pressure: 0.0, backflow: 1.0 } },
    ];
    let physics = Properties { rho: 1.0, eta, gravity: [0.0, 0.0], advection: true, solid_pressure: false };
    Fluid::initialize(mesh, physics, NewtonSettings { max_iterations: 30, tolerance: 1e-10, absolute: 1e-13, reuse: None }, &bcs).unwrap()
}

/// L2 error of the superficial u_x against the parabola 4 y (1 − y) (edge-midpoint rule).
fn parabola_error(f: &Fluid) -> f64 {
    let mut err2 = 0.0;
    for (e, t) in f.mesh.triangles.iter().enumerate() {
        for k in 0..3 {
            let (i, j) = (t[k] as usize, t[(k + 1) % 3] as usize);
            let y = 0.5 * (f.mesh.nodes[i][1] + f.mesh.nodes[j][1]);
            let uh = 0.5 * (f.velocity(i)[0] + f.velocity(j)[0]);
            err2 += f.mesh.area(e) / 3.0 * (uh - 4.0 * y * (1.0 - y)).powi(2);
        }
    }
    err2.sqrt()
}

#[test]
fn uniform_porosity_poiseuille_in_superficial_variables() {
    // With φ uniform, 2ηφ d(v/φ) = 2η d(v): the superficial velocity is the same parabola as for
    // φ = 1 and the pressure gradient the same −8ηU/H². Only the stabilisation (which sees the
    // interstitial speed v/φ) differs, so the error must stay of the φ = 1 size and converge at
    // order 2.
    let mut errors = Vec::new();
    for n in [16, 32, 64] {
        let mut e = [0.0; 2];
        for (slot, phi) in [1.0, 0.5].into_iter().enumerate() {
            let mut f = channel(rectangle([0.0, 0.0], 2.0, 1.0, 2 * n, n), Condition::Velocity([0.0, 0.0]), Condition::Parabolic { max: 1.0 }, 0.1);
            f.set_initial_porosity(&vec![phi; f.mesh.nodes.len()]).unwrap();
            assert!(f.advance(f64::INFINITY).unwrap().converged);
            e[slot] = parabola_error(&f);
        }
        assert!(e[1] <= 1.5 * e[0], "n = {n}: φ = 0.5 error {} vs φ = 1 error {}", e[1], e[0]);
        errors.push(e[1]);
    }
    let order = (errors[1] / errors[2]).log2();
    assert!(order > 1.8, "order {order} ({errors:?})");
}

/// Steady plug flow (slip walls, uniform inflow U = 1) on an nx × nx/4 mesh of the 2 × 1
/// channel with porosity `phi`; returns the largest deviation of v from (U, 0) at nodes within
/// two elements of a change of φ and elsewhere, and the pressure jump from x = 0.25 to x = 1.
fn plug_flow(nx: usize, phi: impl Fn(f64) -> f64, changes: &[f64]) -> (f64, f64, f64) {
    let mesh = rectangle([0.0, 0.0], 2.0, 1.0, nx, nx / 4);
    let mut f = channel(mesh, Condition::Slip, Condition::Velocity([1.0, 0.0]), 0.01);
    let porosity: Vec<f64> = f.mesh.nodes.iter().map(|x| phi(x[0])).collect();
    f.set_initial_porosity(&porosity).unwrap();
    let (steps, steady) = f.solve_steady(0.05, 10.0, 1e-9, 200).unwrap();
    assert!(steady, "{steps} steps");
    let h = 2.0 / nx as f64;
    let (mut near, mut far) = (0.0f64, 0.0f64);
    for (n, x) in f.mesh.nodes.iter().enumerate() {
        let d = (f.velocity(n)[0] - 1.0).abs().max(f.velocity(n)[1].abs());
        if changes.iter().any(|c| (x[0] - c).abs() < 2.5 * h) { near = near.max(d) } else { far = far.max(d) }
    }
    let p_at = |x0: f64| f.mesh.nodes.iter().enumerate().find(|(_, x)| (x[0] - x0).abs() < 1e-9 && (x[1] - 0.5).abs() < 1e-9).map(|(n, _)| f.pressure(n)).unwrap();
    (near, far, p_at(1.0) - p_at(0.25))
}

#[test]
fn plug_flow_through_a_sharp_porosity_step() {
    // φ = 0.5 on the middle third, 1 elsewhere: continuity keeps the superficial velocity at U
    // across the step (the interstitial one doubles), and the pressure drops by the momentum
    // flux balance of the conservative form, ρU²(1/φ − 1) = 1 Pa. The P1 porosity jumps over a
    // single element, where the discrete momentum residual cannot vanish and the PSPG term moves
    // mass: a wiggle local to the jump. Its size does not shrink with h (the jump sharpens with
    // the mesh): on this 48 × 12 mesh we allow 15% of U within two elements of the jump (measured
    // 13.7%) and 2% elsewhere (measured 1.8%). Resolved porosity gradients, as in the coupling,
    // converge: see the next test.
    let step = |x: f64| if (2.0 / 3.0..=4.0 / 3.0).contains(&x) { 0.5 } else { 1.0 };
    let (near, far, jump) = plug_flow(48, step, &[2.0 / 3.0, 4.0 / 3.0]);
    assert!(near < 0.15 && far < 0.02, "deviation near the step {near}, elsewhere {far}");
    assert!((jump + 1.0).abs() < 0.01, "pressure jump {jump}, expected −1 Pa");
}

#[test]
fn plug_flow_through_a_resolved_porosity_ramp_converges() {
    // The same φ = 1 → 0.5 → 1 profile with linear ramps 0.5 wide: the deviation from v = U is
    // below 1% of U everywhere and decreases under refinement (measured 1.0%, 0.81%, 0.70%).
    let ramp = |x: f64| 0.75 + 0.25 * (((x - 1.0).abs() - 1.0 / 3.0) / 0.25).clamp(-1.0, 1.0);
    let worst: Vec<f64> = [24, 48, 96].iter().map(|&nx| { let (a, b, _) = plug_flow(nx, ramp, &[]); a.max(b) }).collect();
    assert!(worst.iter().all(|&w| w < 0.0105), "{worst:?}");
    assert!(worst[2] < worst[0], "{worst:?}");
}

#[test]
fn mass_is_conserved_when_the_porosity_changes_in_time() {
    // ∂φ/∂t + ∇·v = 0 integrated over the domain: ∫∇·v dΩ = −∫∂φ/∂t dΩ, to solver tolerance
    // (the PSPG term vanishes for the constant test function q = 1).
    let mesh = rectangle([0.0, 0.0], 2.0, 1.0, 32, 16);
    let mut f = channel(mesh, Condition::Velocity([0.0, 0.0]), Condition::Parabolic { max: 0.1 }, 0.01);
    f.newton.tolerance = 1e-12;
    let mut phi = vec![1.0; f.mesh.nodes.len()];
    f.set_initial_porosity(&phi).unwrap();
    let dt = 0.01;
    for step in 0..10 {
        // A porous blob that grows: φ decreases inside a disc of growing radius.
        let radius = 0.1 + 0.03 * step as f64;
        for (n, x) in f.mesh.nodes.iter().enumerate() {
            let d = ((x[0] - 1.0).powi(2) + (x[1] - 0.5).powi(2)).sqrt();
            phi[n] = if d < radius { 0.6 } else { 1.0 };
        }
        f.set_porosity(&phi).unwrap();
        let report = f.advance(dt).unwrap();
        assert!(report.converged);
        let (mut div, mut dphi) = (0.0, 0.0);
        for (e, t) in f.mesh.triangles.iter().enumerate() {
            let a = f.mesh.area(e);
            let p = t.map(|i| f.mesh.nodes[i as usize]);
            let v = t.map(|i| f.velocity(i as usize));
            // ∇·v of the P1 field: Σ_i v_i · ∇N_i.
            for i in 0..3 {
                let (j, k) = ((i + 1) % 3, (i + 2) % 3);
                let grad = [(p[j][1] - p[k][1]) / (2.0 * a), (p[k][0] - p[j][0]) / (2.0 * a)];
                div += a * (v[i][0] * grad[0] + v[i][1] * grad[1]);
            }
            dphi += a * t.iter().map(|&i| f.phi[i as usize] - f.phi_old[i as usize]).sum::<f64>() / 3.0 / dt;
        }
        assert!((div + dphi).abs() <= 1e-9 * dphi.abs().max(1e-3), "step {step}: ∫∇·v = {div}, ∫∂φ/∂t = {dphi}");
    }
}
