//! A deep pile with the solver's default settings comes to rest, and a step then costs about one
//! local solve per contact, the queue's promise (docs/design.md §2.4: "a column at rest costs almost
//! nothing"). With the normal residual fixed at its upper bound (`relative_residual` = 0) the
//! same pile keeps bouncing for ever (granular::dynamics::RELATIVE_RESIDUAL).

use granular::dynamics::{SolverMethod, SolverSettings, RELATIVE_RESIDUAL, REST_RESIDUAL};
use granular::geometry::Vec2;
use granular::pipeline::{FrictionTable, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;

const R0: f64 = 1.075e-3;
const TOL: f64 = 1e-6;
const DT: f64 = 2.5e-4;
/// Rows of the pile: about 60 layers, a depth at which a fixed normal residual of 1/2 keeps the
/// pile bouncing (measured: KE/m 3e-5 to 2e-4 J/kg over 1 s, 7.8 local solves per contact).
const ROWS: usize = 60;
const COLUMNS: usize = 48;

/// A triangular lattice of disks (radii R0 ± 5%), three consecutive disks of a row joined into a
/// rod, each disk dropped to 1e-7 m above its highest support; a floor and two walls.
fn lattice_pile(relative_residual: f64) -> World {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let r_max = 1.05 * R0;
    let (gap, s) = (1e-7, 2.0 * r_max + 1e-7);
    let radii: Vec<f64> = (0..ROWS * COLUMNS).map(|_| R0 * rng.random_range(0.95..1.05)).collect();
    let mut centres = vec![Vec2::zeros(); ROWS * COLUMNS];
    for j in 0..ROWS {
        for i in 0..COLUMNS {
            let k = j * COLUMNS + i;
            let x = r_max + gap + i as f64 * s + if j % 2 == 1 { 0.5 * s } else { 0.0 };
            let mut y = radii[k] + gap;
            for o in (j.saturating_sub(2) * COLUMNS)..(j * COLUMNS) {
                let (reach, dx) = (radii[k] + radii[o] + gap, x - centres[o].x);
                if dx.abs() < reach {
                    y = y.max(centres[o].y + (reach * reach - dx * dx).sqrt());
                }
            }
            centres[k] = Vec2::new(x, y);
        }
    }
    let width = (COLUMNS as f64 + 0.5) * s + 2.0 * (r_max + gap);
    let mut friction = FrictionTable::new(2);
    friction.set(0, 0, 0.9);
    friction.set(0, 1, 0.3);
    let solver = SolverSettings { relative_residual, ..SolverSettings::new(SolverMethod::Queue, TOL, 2000) };
    let settings = common::world_settings(solver, r_max);
    let mut w = World::empty(friction, Vec2::new(0.0, -9.81), settings);
    let h = 0.5;
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(width, 0.0), 1);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.0, h), 1);
    w.add_wall(Vec2::new(width, 0.0), Vec2::new(width, h), 1);
    for j in 0..ROWS {
        for i0 in (0..COLUMNS).step_by(3) {
            let disks: Vec<(Vec2, f64)> = (i0..i0 + 3).map(|i| (centres[j * COLUMNS + i], radii[j * COLUMNS + i])).collect();
            w.add_grain(Vec2::zeros(), 0.0, &disks, 1840.0, 0);
        }
    }
    w
}

#[test]
fn deep_pile_comes_to_rest_at_one_local_solve_per_contact() {
    let mut w = lattice_pile(RELATIVE_RESIDUAL);
    // 0.2 s to settle (measured: the lattice compacts and is at KE/m ≈ 1e-8 J/kg by 0.1 s).
    for _ in 0..800 {
        w.advance(DT);
    }
    let (solves0, steps0) = (w.stats.local_solves, w.stats.sub_steps);
    let mut contacts = 0u64;
    let mut ke_max = 0.0f64;
    for _ in 0..200 {
        w.advance(DT);
        contacts += w.contacts.len() as u64;
        ke_max = ke_max.max(w.specific_kinetic_energy());
    }
    assert_eq!(w.stats.sub_steps - steps0, 200, "one sub-step per step at rest");
    assert_eq!(w.stats.unconverged, 0);
    // Bound as in tests/physics.rs: at rest each contact's normal velocity error is below the
    // floor REST_RESIDUAL (tol/2)/Δt (the relative part, 0.01 v_rms, is smaller still below this
    // bound) and errors add up along at most ROWS contacts in series, so KE/m ≤ ½ v²,
    // v = ROWS · 0.03 · (tol/2)/Δt = 3.6e-3 m/s, i.e. 6.5e-6 J/kg (measured ≈ 1e-8).
    let v = ROWS as f64 * REST_RESIDUAL * 0.5 * TOL / DT;
    assert!(ke_max <= 0.5 * v * v, "KE/m reached {ke_max:e} J/kg");
    // At rest every contact is solved once and a few again: measured 1.01-1.07 per contact on
    // 3k- and 10k-disk piles; a bouncing pile needs 7 or more.
    let per_contact = (w.stats.local_solves - solves0) as f64 / contacts as f64;
    assert!(per_contact <= 1.5, "{per_contact:.2} local solves per contact and step");
    assert!(w.stats.max_penetration <= TOL, "penetration {:e}", w.stats.max_penetration);
}

#[test]
fn at_a_fixed_normal_residual_the_same_pile_keeps_moving() {
    // The reason for the relative criterion, kept as a check that the pile above is a hard case:
    // without it the pile is still moving after the same 0.2 s (measured KE/m 3e-5 to 2e-4 J/kg,
    // 7.8 local solves per contact), well above the bound the default meets.
    let mut w = lattice_pile(0.0);
    let mut ke_min = f64::INFINITY;
    for step in 0..1000 {
        w.advance(DT);
        if step >= 800 {
            ke_min = ke_min.min(w.specific_kinetic_energy());
        }
    }
    let v = ROWS as f64 * REST_RESIDUAL * 0.5 * TOL / DT;
    assert!(ke_min > 0.5 * v * v, "KE/m fell to {ke_min:e} J/kg");
}
