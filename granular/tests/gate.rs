//! The gate: a wall on a kinematic body, removed at once or lifted at a prescribed velocity.

use granular::dynamics::{SolverMethod, SolverSettings};
use granular::geometry::Vec2;
use granular::pipeline::{FrictionTable, World};

mod common;

fn world() -> World {
    let mut friction = FrictionTable::new(2);
    friction.set(0, 0, 0.5);
    friction.set(0, 1, 0.5);
    let settings = common::world_settings(SolverSettings::new(SolverMethod::Queue, 1e-6, 500), 1e-3);
    World::empty(friction, Vec2::new(0.0, -9.81), settings)
}

#[test]
fn a_lifted_gate_moves_at_its_velocity_and_holds_the_grains_below_its_edge() {
    let r = 1e-3;
    let mut w = world();
    w.add_wall(Vec2::new(-0.05, 0.0), Vec2::new(0.05, 0.0), 1);
    // A column of 5 disks leaning on the gate at x = 2r (a slight tilt pushes them onto it).
    let gate = w.add_wall(Vec2::new(2.0 * r, 0.0), Vec2::new(2.0 * r, 0.02), 1);
    let disks: Vec<usize> = (0..5).map(|i| w.add_grain(Vec2::new(r + 1e-4 * i as f64, r + 2.0 * r * i as f64), 0.0, &[(Vec2::zeros(), r)], 1840.0, 0)).collect();
    let body = w.segments.body[gate] as usize;
    let lift = 0.1;
    w.bodies.velocity[body] = Vec2::new(0.0, lift);
    let y0 = w.bodies.position[body].y;
    for _ in 0..50 {
        w.advance(1e-3);
        // The gate's bottom edge is at y = lift t; disks entirely above it cannot pass it.
        let bottom = w.bodies.position[body].y - y0;
        for &k in &disks {
            let x = w.bodies.position[k];
            if x.y - r > bottom + 1e-6 {
                assert!(x.x + r <= 2.0 * r + 1e-6, "a disk passed through the gate: {x:?}");
            }
        }
    }
    // Kinematic: the prescribed velocity is exact, whatever the contact forces.
    assert!((w.bodies.position[body].y - y0 - lift * 0.05).abs() < 1e-12);
    assert_eq!(w.bodies.velocity[body], Vec2::new(0.0, lift));
}

#[test]
fn a_removed_gate_releases_the_grains() {
    let r = 1e-3;
    let gate_x = 2.0 * r + 0.6e-3;
    let mut w = world();
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.05, 0.0), 1);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.0, 0.02), 1);
    let gate = w.add_wall(Vec2::new(gate_x, 0.0), Vec2::new(gate_x, 0.02), 1);
    // Two disks in a column between the left wall and the gate; the top one leans on the gate.
    w.add_grain(Vec2::new(r, r), 0.0, &[(Vec2::zeros(), r)], 1840.0, 0);
    let top = w.add_grain(Vec2::new(gate_x - r, r + (4.0 * r * r - 0.36e-6).sqrt() + 1e-7), 0.0, &[(Vec2::zeros(), r)], 1840.0, 0);
    for _ in 0..50 {
        w.advance(1e-3);
    }
    assert!(w.bodies.position[top].x + r <= gate_x + 1e-6, "the closed gate must hold the top disk");
    w.remove_segment(gate);
    for _ in 0..300 {
        w.advance(1e-3);
    }
    // Without the gate the top disk rolls off the bottom one, past where the gate was.
    assert!(w.bodies.position[top].x > gate_x + r, "top disk stayed at {:?}", w.bodies.position[top]);
}
