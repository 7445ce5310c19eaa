//! Physics of the NSCD solver against analytic solutions (docs/design.md §2).

use granular::dynamics::{solve_contacts, Bodies, Contact, ContactKey, SolverMethod, SolverSettings};
use granular::geometry::{collinear_clump, disk_disk, MassProperties, Vec2};
use granular::pipeline::{FrictionTable, World, WorldSettings};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

mod common;

const GRAIN: u8 = 0;
const WALL: u8 = 1;
const RHO: f64 = 1840.0;
const G: f64 = 9.81;
/// The study's geometric tolerance (m).
const TOL: f64 = 1e-6;

fn settings(method: SolverMethod, tolerance: f64) -> WorldSettings {
    common::world_settings(SolverSettings::new(method, tolerance, 2000), 1e-3)
}

fn world(mu_grain: f64, mu_wall: f64, tolerance: f64) -> World {
    let mut friction = FrictionTable::new(2);
    friction.set(GRAIN, GRAIN, mu_grain);
    friction.set(GRAIN, WALL, mu_wall);
    World::empty(friction, Vec2::new(0.0, -G), settings(SolverMethod::Queue, tolerance))
}

fn rod(n: usize, r: f64) -> Vec<(Vec2, f64)> {
    collinear_clump(n, r).into_iter().map(|x| (x, r)).collect()
}

#[test]
fn dropped_disk_stops_dead_without_penetrating() {
    let r = 1e-3;
    let mut w = world(0.3, 0.3, TOL);
    w.add_wall(Vec2::new(-0.05, 0.0), Vec2::new(0.05, 0.0), WALL);
    let k = w.add_grain(Vec2::new(0.0, 0.02), 0.0, &[(Vec2::zeros(), r)], RHO, GRAIN);
    let dt = 1e-3;
    let mut landed = false;
    for _ in 0..300 {
        w.advance(dt);
        let (y, vy) = (w.bodies.position[k].y, w.bodies.velocity[k].y);
        if !w.contacts.is_empty() && w.contacts[0].impulse_n > 0.0 {
            landed = true;
        }
        if landed {
            // Perfectly inelastic: once the impulse acts, the normal velocity is zero up to the
            // solver's velocity tolerance tol/Δt; a bounce would be of order the impact speed
            // (≈ 0.6 m/s here).
            assert!(vy.abs() <= TOL / w.last_dt, "bounce: vy = {vy}");
            assert!(y - r >= -TOL, "penetration {}", r - y);
        }
    }
    assert!(landed);
    assert!(w.stats.max_penetration <= TOL, "max penetration {}", w.stats.max_penetration);
    assert_eq!(w.stats.unconverged, 0);
}

/// A 3-disk block lying along an incline of angle α; returns its velocity down the slope after
/// `t` seconds from rest.
fn block_on_incline(alpha: f64, mu: f64, t: f64) -> f64 {
    let r = 1e-3;
    let mut w = world(0.0, mu, 1e-9);
    let dir = Vec2::new(alpha.cos(), alpha.sin());
    let normal = Vec2::new(-alpha.sin(), alpha.cos());
    w.add_wall(-dir * 0.2, dir * 0.2, WALL);
    let k = w.add_grain(normal * r, alpha, &rod(3, r), RHO, GRAIN);
    let dt = 1e-3;
    for _ in 0..(t / dt).round() as usize {
        w.advance(dt);
    }
    assert_eq!(w.stats.unconverged, 0);
    // The block never leaves the plane or rotates: it slides or sticks as a whole.
    assert!((w.bodies.angle[k] - alpha).abs() < 1e-6);
    -w.bodies.velocity[k].dot(&dir)
}

#[test]
fn block_on_incline_sticks_below_friction_angle() {
    // tan 20° = 0.364 < μ = 0.5: static friction holds it.
    let v = block_on_incline(20f64.to_radians(), 0.5, 0.2);
    // At rest up to the solver tolerance (1e-9 m over Δt ≥ 1e-3/8 s ⇒ |v| ≤ 1e-5 m/s).
    assert!(v.abs() < 1e-5, "v = {v}");
}

#[test]
fn block_on_incline_slides_with_coulomb_acceleration() {
    let (alpha, mu, t) = (30f64.to_radians(), 0.3, 0.2);
    let v = block_on_incline(alpha, mu, t);
    let a_exact = G * (alpha.sin() - mu * alpha.cos());
    // Moreau–Jean integrates a constant acceleration exactly in velocity; the only error is
    // the Gauss–Seidel residual (tol/Δt per step with tol = 1e-9 m), far below 1e-6 relative.
    let rel = (v / t - a_exact).abs() / a_exact;
    assert!(rel < 1e-6, "a = {}, expected {a_exact}, rel err {rel}", v / t);
}

#[test]
fn clump_inertia_matches_analytic_value() {
    let r = 1.075e-3;
    for n in 1..=5 {
        let props = MassProperties::of_disks(&rod(n, r), RHO);
        let m_disk = RHO * PI * r * r;
        // n disks of mass m at x_i = (2i − n + 1) r: I = n m r² (1/2 + (n² − 1)/3).
        let nf = n as f64;
        let exact = nf * m_disk * r * r * (0.5 + (nf * nf - 1.0) / 3.0);
        assert!((props.mass - nf * m_disk).abs() <= 1e-12 * props.mass);
        assert!(props.centre.norm() < 1e-15);
        assert!((props.inertia - exact).abs() <= 1e-12 * exact, "n = {n}: {} vs {exact}", props.inertia);
    }
}

#[test]
fn tipped_rod_pivots_about_its_contact_point() {
    // A 3-disk rod tilted by θ rests on its lowest disk. Released from rest with sticking
    // friction, the first Moreau–Jean step must give the pivot motion about the contact point P:
    // ω = −m g d_x Δt / (I_G + m |d|²), d = x_G − P, and a contact point at rest.
    let (r, theta) = (1e-3, 30f64.to_radians());
    let mut w = world(0.0, 0.9, 1e-12);
    w.add_wall(Vec2::new(-0.1, 0.0), Vec2::new(0.1, 0.0), WALL);
    let axis = Vec2::new(theta.cos(), theta.sin());
    let low = Vec2::new(0.0, r);
    let k = w.add_grain(low + axis * 2.0 * r, theta, &rod(3, r), RHO, GRAIN);
    // Run exactly one sub-step: a tiny Δt keeps n_sub = 1.
    let dt = 1e-5;
    assert_eq!(w.advance(dt), 1);
    let (m, ig) = (w.bodies.mass[k], w.bodies.inertia[k]);
    let d = low + axis * 2.0 * r - Vec2::new(0.0, 0.0);
    let omega_exact = -m * G * d.x * dt / (ig + m * d.norm_squared());
    let omega = w.bodies.omega[k];
    assert!((omega - omega_exact).abs() <= 1e-9 * omega_exact.abs(), "ω = {omega}, expected {omega_exact}");
    let c = &w.contacts[0];
    assert!(c.impulse_t.abs() < 0.9 * c.impulse_n, "the rod must stick for this test to apply");
    // Centre velocity = ω × d (rigid rotation about P).
    let v_exact = Vec2::new(-omega * d.y, omega * d.x);
    assert!((w.bodies.velocity[k] - v_exact).norm() <= 1e-9 * v_exact.norm());
}

/// Random non-overlapping disks and rods in a box, with random velocities.
fn random_pile(seed: u64, n: usize) -> (Bodies, Vec<(usize, Vec2, f64)>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut bodies = Bodies::default();
    let mut disks: Vec<(usize, Vec2, f64)> = Vec::new();
    bodies.push(Vec2::zeros(), 0.0, 0.0, 0.0, WALL);
    while bodies.len() < n + 1 {
        let r = rng.random_range(0.9e-3..1.1e-3);
        let len = rng.random_range(1..=4);
        let c = Vec2::new(rng.random_range(0.0..0.03), rng.random_range(r..0.03));
        let angle = rng.random_range(-PI..PI);
        let local = rod(len, r);
        let world: Vec<Vec2> = local.iter().map(|(x, _)| c + granular::geometry::rotate(*x, angle)).collect();
        let clear = world.iter().all(|x| {
            x.y >= r && disks.iter().all(|(_, y, ry)| (x - y).norm() >= r + ry)
        });
        if !clear {
            continue;
        }
        let props = MassProperties::of_disks(&local, RHO);
        let k = bodies.push(c, angle, props.mass, props.inertia, GRAIN);
        bodies.velocity[k] = Vec2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
        bodies.omega[k] = rng.random_range(-50.0..50.0);
        disks.extend(world.into_iter().map(|x| (k, x, r)));
    }
    (bodies, disks)
}

/// Potential contacts of a random pile (gap below 0.5 mm), floor included.
fn pile_contacts(bodies: &Bodies, disks: &[(usize, Vec2, f64)], mu: f64) -> Vec<Contact> {
    let mut contacts = Vec::new();
    for (i, &(a, xa, ra)) in disks.iter().enumerate() {
        let floor = disk_disk(xa, ra, Vec2::new(xa.x, -1e3), 1e3);
        if floor.gap < 5e-4 {
            contacts.push(Contact::new(ContactKey::DiskSegment { disk: i as u32, segment: 0 }, a, 0, &floor, mu, bodies));
        }
        for (j, &(b, xb, rb)) in disks.iter().enumerate().skip(i + 1) {
            let p = disk_disk(xa, ra, xb, rb);
            if a != b && p.gap < 5e-4 {
                contacts.push(Contact::new(ContactKey::DiskDisk { disk: i as u32, other: j as u32 }, a, b, &p, mu, bodies));
            }
        }
    }
    contacts
}

fn solve_pile(seed: u64, mu: f64, method: SolverMethod, tol: f64, dt: f64) -> (Bodies, Bodies, Vec<Contact>) {
    let (mut bodies, disks) = random_pile(seed, 60);
    for v in bodies.velocity.iter_mut().skip(1) {
        *v += Vec2::new(0.0, -G * dt);
    }
    let mut contacts = pile_contacts(&bodies, &disks, mu);
    assert!(contacts.len() > 30, "pile too sparse: {} contacts", contacts.len());
    let free = bodies.clone();
    let s = SolverSettings::new(method, tol, 100_000);
    let report = solve_contacts(&mut contacts, &mut bodies, dt, &s);
    assert!(report.converged);
    (free, bodies, contacts)
}

#[test]
fn kinetic_energy_never_increases_through_a_contact_solve() {
    let (dt, tol) = (1e-2, 1e-10);
    for seed in 0..8 {
        for mu in [0.0, 0.3, 0.9] {
            let (free, after, contacts) = solve_pile(seed, mu, SolverMethod::Queue, tol, dt);
            // At convergence P·U⁺ ≤ 0 for inelastic Coulomb contacts with g ≥ 0, so
            // KE⁺ − KE_free = P·U⁺ − ½ PᵀWP ≤ 0; the Gauss–Seidel residual (|ΔU| ≤ tol/Δt)
            // allows at most Σ P_n tol/Δt on top.
            let slack: f64 = contacts.iter().map(|c| c.impulse_n * tol / dt).sum();
            let (k0, k1) = (free.kinetic_energy(), after.kinetic_energy());
            assert!(k1 <= k0 + slack, "seed {seed}, μ {mu}: KE {k0} → {k1}");
            let active = contacts.iter().filter(|c| c.impulse_n > 0.0).count();
            assert!(active >= 10, "seed {seed}: only {active} active contacts, the test would be vacuous");
        }
    }
}

#[test]
fn queue_and_sweep_reach_the_same_solution() {
    let (dt, tol) = (1e-3, 1e-10);
    for seed in 0..4 {
        // Frictionless: the post-contact velocities minimise the kinetic energy over the
        // Signorini cone, a strictly convex problem with a unique solution; both iterations stop
        // within tol/Δt of it in every contact velocity, so the body velocities agree to a small
        // multiple of tol/Δt (1e-6 m/s here).
        let (_, queue, _) = solve_pile(seed, 0.0, SolverMethod::Queue, tol, dt);
        let (_, sweep, _) = solve_pile(seed, 0.0, SolverMethod::Sweep, tol, dt);
        for k in 0..queue.len() {
            assert!((queue.velocity[k] - sweep.velocity[k]).norm() < 10.0 * tol / dt, "seed {seed} body {k}");
        }
        // Frictional: both satisfy the contact laws to the tolerance.
        for method in [SolverMethod::Queue, SolverMethod::Sweep] {
            let (_, bodies, contacts) = solve_pile(seed, 0.9, method, tol, dt);
            for c in &contacts {
                let (un, ut) = c.relative_velocity(&bodies);
                let un = un + c.gap / dt;
                assert!(c.impulse_n >= 0.0 && un >= -2.0 * tol / dt, "Signorini violated: {un}");
                assert!(c.impulse_n * un.abs() <= c.impulse_n * 2.0 * tol / dt + 1e-18, "complementarity");
                assert!(c.impulse_t.abs() <= 0.9 * c.impulse_n * (1.0 + 1e-12), "Coulomb cone");
                if ut.abs() > 2.0 * tol / dt {
                    assert!((c.impulse_t + 0.9 * c.impulse_n * ut.signum()).abs() <= 1e-9 * c.impulse_n, "sliding law");
                }
            }
        }
    }
}

/// Settles a heap of 8 rows of rods for 1 s, then watches it for another second.
/// Returns (largest KE/m seen at rest, largest drift of a grain, largest interpenetration).
fn heap_at_rest(tol: f64) -> (f64, f64, f64) {
    let r = 1e-3;
    let mut w = world(0.9, 0.3, tol);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.04, 0.0), WALL);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.0, 0.05), WALL);
    w.add_wall(Vec2::new(0.04, 0.0), Vec2::new(0.04, 0.05), WALL);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for row in 0..HEAP_ROWS {
        for col in 0..5 {
            let x = 0.004 + col as f64 * 0.0075 + rng.random_range(0.0..0.0005);
            let y = 0.002 + row as f64 * 0.0035;
            w.add_grain(Vec2::new(x, y), rng.random_range(-0.2..0.2), &rod(3, r), RHO, GRAIN);
        }
    }
    let dt = 1e-3;
    for _ in 0..1000 {
        w.advance(dt);
    }
    let mass = w.bodies.dynamic_mass();
    let before = w.bodies.position.clone();
    w.stats.max_penetration = 0.0;
    let mut ke_max = 0.0f64;
    for _ in 0..HEAP_STEPS {
        w.advance(dt);
        ke_max = ke_max.max(w.bodies.kinetic_energy() / mass);
    }
    assert_eq!(w.stats.unconverged, 0);
    let drift = w.bodies.position.iter().zip(&before).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    (ke_max, drift, w.stats.max_penetration)
}

const HEAP_ROWS: usize = 8;
const HEAP_STEPS: usize = 1000;

#[test]
fn pile_at_rest_does_not_creep() {
    // At rest, every contact's velocity error is below tol/Δt (the solver's stopping rule) and
    // errors add up along at most HEAP_ROWS contacts in series from the floor, so a grain's
    // velocity noise is below v_noise = HEAP_ROWS tol/Δt and KE/m ≤ ½ v_noise². The noise is
    // uncorrelated from step to step (each step's gap correction g/Δt undoes the last one's
    // error), so positions random-walk by at most √N v_noise Δt over N steps: no systematic
    // creep. Interpenetration stays below the tolerance by construction of the stopping rule.
    // The study's tolerance (1e-6 m) and a tight one (1e-8 m) must both obey these bounds.
    let dt = 1e-3;
    for tol in [1e-6, 1e-8] {
        let (ke_max, drift, penetration) = heap_at_rest(tol);
        let v_noise = HEAP_ROWS as f64 * tol / dt;
        assert!(ke_max <= 0.5 * v_noise * v_noise, "tol {tol}: KE/m reached {ke_max:e}");
        let walk = (HEAP_STEPS as f64).sqrt() * v_noise * dt;
        assert!(drift <= walk, "tol {tol}: drift {drift:e} m over {HEAP_STEPS} steps, bound {walk:e}");
        assert!(penetration <= tol, "tol {tol}: penetration {penetration:e}");
    }
}
