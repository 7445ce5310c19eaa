//! Warm start of an advance from the recorded sub-step forces of another advance from the same
//! state (the predictor–corrector's final advance from its prediction, granular::coupling).

use granular::dynamics::{SolverMethod, SolverSettings};
use granular::geometry::{collinear_clump, Vec2};
use granular::pipeline::{FrictionTable, SubstepForces, Warm, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;

const GRAIN: u8 = 0;
const WALL: u8 = 1;
const TOL: f64 = 1e-6;
const DT: f64 = 1e-3;

/// Rods of 3 disks dropped in rows into a box, 0.08 s into their fall: the lower rows have
/// landed and the upper ones still hit them.
fn falling_heap() -> World {
    let solver = SolverSettings::new(SolverMethod::Queue, TOL, 2000);
    let settings = common::world_settings(solver, 1e-3);
    let mut friction = FrictionTable::new(2);
    friction.set(GRAIN, GRAIN, 0.9);
    friction.set(GRAIN, WALL, 0.3);
    let mut w = World::empty(friction, Vec2::new(0.0, -9.81), settings);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.04, 0.0), WALL);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.0, 0.08), WALL);
    w.add_wall(Vec2::new(0.04, 0.0), Vec2::new(0.04, 0.08), WALL);
    let r = 1e-3;
    let rod: Vec<(Vec2, f64)> = collinear_clump(3, r).into_iter().map(|x| (x, r)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for row in 0..10 {
        for col in 0..5 {
            let x = 0.004 + col as f64 * 0.0075 + rng.random_range(0.0..0.0005);
            let y = 0.002 + row as f64 * 0.005;
            w.add_grain(Vec2::new(x, y), rng.random_range(-0.5..0.5), &rod, 1840.0, GRAIN);
        }
    }
    for _ in 0..80 {
        w.advance(DT);
    }
    w
}

/// Re-running a recorded advance from its own forces starts every sub-step's solve at a
/// converged state: far fewer local solves than the ordinary warm start from the previous
/// sub-step, and the same end state within the tolerance.
#[test]
fn an_advance_warm_started_from_its_own_record_is_cheaper_and_agrees() {
    let start = falling_heap();
    let solves = |w: &World| w.stats.local_solves - start.stats.local_solves;
    let mut record = SubstepForces::default();
    let mut recorded = start.clone();
    let n = recorded.advance_warm(DT, Warm::Record(&mut record));
    assert_eq!(record.len(), n as usize);
    let mut replayed = start.clone();
    assert_eq!(replayed.advance_warm(DT, Warm::From(&record)), n);
    let mut ordinary = start.clone();
    ordinary.advance(DT);
    assert_eq!(ordinary.bodies.position, recorded.bodies.position, "recording changes nothing");
    eprintln!("local solves: ordinary {}, from the record {}, contacts {}, sub-steps {n}", solves(&ordinary), solves(&replayed), start.contacts.len());
    assert!(3 * solves(&replayed) < solves(&ordinary));
    assert_eq!(replayed.stats.unconverged, start.stats.unconverged);
    // Each contact's law holds to (tol/2)/Δt in both solves, so the velocities differ by at
    // most about tol/h and the positions by about tol per sub-step.
    let drift = replayed.bodies.position.iter().zip(&recorded.bodies.position).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    assert!(drift <= n as f64 * TOL, "drift {drift} m");
}

/// An empty record is the ordinary warm start, bit for bit.
#[test]
fn an_empty_record_is_the_ordinary_warm_start() {
    let start = falling_heap();
    let mut a = start.clone();
    a.advance_warm(DT, Warm::From(&SubstepForces::default()));
    let mut b = start.clone();
    b.advance(DT);
    assert_eq!(a.bodies.position, b.bodies.position);
    assert_eq!(a.bodies.velocity, b.bodies.velocity);
}
