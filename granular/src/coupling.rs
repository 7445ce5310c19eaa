//! What the granular solver gives the fluid and takes from it (docs/design.md §4.5, docs/protocol.md):
//! per-disk state out, per-disk interaction forces in, turned into a force and a torque on each
//! grain that are held constant over the coupled step's sub-steps.

use crate::geometry::Vec2;
use crate::pipeline::World;
use schemas::protocol::{DiskForce, DiskState};
use std::f64::consts::PI;

/// The state of every disk: centre, velocity of the centre u + ω × r, its grain's ω, radius,
/// volume π r² · `volume_scale`, the inverse of its share of the grain's mass,
/// 1/m_k = 1/(m_grain · r_k² / Σ_j r_j²) (the mass its drag acts on in the implicit scheme), and
/// the number of its grain's touching contacts ([`World::touching_contacts`]).
pub fn disk_states(world: &World, volume_scale: f64) -> Vec<DiskState> {
    let (b, d) = (&world.bodies, &world.disks);
    let contacts = world.touching_contacts();
    let mut grain_area = vec![0.0; b.len()];
    for i in 0..d.len() {
        grain_area[d.body[i] as usize] += PI * d.radius[i] * d.radius[i];
    }
    (0..d.len())
        .map(|i| {
            let k = d.body[i] as usize;
            let r = d.world[i] - b.position[k];
            let u = b.velocity[k] + Vec2::new(-r.y, r.x) * b.omega[k];
            let area = PI * d.radius[i] * d.radius[i];
            DiskState {
                position: [d.world[i].x, d.world[i].y],
                velocity: [u.x, u.y],
                angular_velocity: b.omega[k],
                radius: d.radius[i],
                volume: area * volume_scale,
                inverse_mass: b.inv_mass[k] * grain_area[k] / area,
                grain: k as u32,
                contacts: contacts[k],
                grain_position: [b.position[k].x, b.position[k].y],
            }
        })
        .collect()
}

/// Sets each grain's external load from the disks' interaction forces: F_k = Σ_{i∈k} f_i and
/// T_k = Σ_{i∈k} (x_i − x_k) × f_i, with f_i = drag + pressure force at the disk's centre.
///
/// If the grains had no external load before (the first step of an immersed run, prepared dry),
/// the contact forces kept for the warm start carry the grains' full weight, and are scaled by
/// the [`load_ratio`] λ first: a packing at rest under its weight W with contact forces R is in
/// equilibrium under λW with the forces λR, which stay inside every Coulomb cone.
pub fn set_fluid_forces(world: &mut World, forces: &[DiskForce]) {
    let was_dry = world.external_force.is_empty();
    let n = world.bodies.len();
    world.external_force = vec![Vec2::zeros(); n];
    world.external_torque = vec![0.0; n];
    for (i, f) in forces.iter().enumerate() {
        let k = world.disks.body[i] as usize;
        let force = Vec2::new(f.drag[0] + f.pressure[0], f.drag[1] + f.pressure[1]);
        let r = world.disks.world[i] - world.bodies.position[k];
        world.external_force[k] += force;
        world.external_torque[k] += r.x * force.y - r.y * force.x;
    }
    if let (true, Some(lambda)) = (was_dry, load_ratio(world)) {
        for c in &mut world.broad.candidates {
            c.force_n *= lambda;
            c.force_t *= lambda;
        }
    }
}

/// The fraction of the grains' weight left to them by the external forces,
/// λ = max(0, Σ_k (m_k g + F_k)·ĝ / Σ_k m_k |g|) over the dynamic grains, ĝ = g/|g|: 1 − ρ_f/ρ_s
/// for grains of density ρ_s in a fluid of density ρ_f at rest (buoyancy alone). `None` without
/// gravity or dynamic grains.
pub fn load_ratio(world: &World) -> Option<f64> {
    let g = world.gravity.norm();
    let b = &world.bodies;
    let weight: f64 = (0..b.len()).filter(|&k| b.is_dynamic(k)).map(|k| b.mass[k] * g).sum();
    if weight <= 0.0 {
        return None;
    }
    let down = world.gravity / g;
    let load: f64 = (0..b.len()).filter(|&k| b.is_dynamic(k)).map(|k| b.mass[k] * g + world.external_force[k].dot(&down)).sum();
    Some((load / weight).max(0.0))
}

/// The total force of the fluid on the grains, Σ_i f_i (N/m): the momentum the fluid must lose.
pub fn total_force(forces: &[DiskForce]) -> [f64; 2] {
    forces.iter().fold([0.0; 2], |acc, f| [acc[0] + f.drag[0] + f.pressure[0], acc[1] + f.drag[1] + f.pressure[1]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{SolverMethod, SolverSettings};
    use crate::pipeline::{FrictionTable, WorldSettings};

    fn rod() -> World {
        let solver = SolverSettings::new(SolverMethod::Queue, 1e-6, 300);
        let settings = WorldSettings { solver, alert_distance: 1e-3, max_halvings: 4, max_displacement_fraction: 0.125, min_substeps: 1 };
        let mut w = World::empty(FrictionTable::new(1), Vec2::zeros(), settings);
        let disks: Vec<(Vec2, f64)> = (0..3).map(|i| (Vec2::new(2e-3 * i as f64, 0.0), 1e-3)).collect();
        w.add_grain(Vec2::new(0.1, 0.2), 0.3, &disks, 2000.0, 0);
        w
    }

    #[test]
    fn disk_masses_add_up_to_the_grain_and_velocities_are_rigid() {
        let mut w = rod();
        w.bodies.velocity[0] = Vec2::new(0.5, -0.2);
        w.bodies.omega[0] = 3.0;
        let states = disk_states(&w, 1.0);
        let mass: f64 = states.iter().map(|s| 1.0 / s.inverse_mass).sum();
        assert!((mass - w.bodies.mass[0]).abs() <= 1e-14 * mass);
        for s in &states {
            let r = [s.position[0] - s.grain_position[0], s.position[1] - s.grain_position[1]];
            assert!((s.velocity[0] - (0.5 - 3.0 * r[1])).abs() < 1e-15);
            assert!((s.velocity[1] - (-0.2 + 3.0 * r[0])).abs() < 1e-15);
        }
    }

    /// A force on the end disk only gives the grain that force and the torque r × f; one
    /// free-velocity stage then changes u by Δt F/m and ω by Δt T/I exactly.
    #[test]
    fn an_off_centre_force_gives_force_and_torque() {
        let mut w = rod();
        let mut forces = vec![DiskForce::default(); 3];
        forces[2] = DiskForce { drag: [0.0, 1e-3], pressure: [0.0, 1e-3] };
        set_fluid_forces(&mut w, &forces);
        let r = w.disks.world[2] - w.bodies.position[0];
        assert_eq!(w.external_force[0], Vec2::new(0.0, 2e-3));
        assert!((w.external_torque[0] - r.x * 2e-3).abs() < 1e-18);
        w.free_velocity(1e-3);
        assert!((w.bodies.velocity[0].y - 1e-3 * 2e-3 / w.bodies.mass[0]).abs() < 1e-15);
        assert!((w.bodies.omega[0] - 1e-3 * r.x * 2e-3 / w.bodies.inertia[0]).abs() < 1e-12);
    }

    /// Buoyancy alone, f_i = −ρ_f π r_i² g on every disk, leaves the grain the fraction
    /// 1 − ρ_f/ρ_s of its weight (ρ_s = 2000, ρ_f = 1000 kg/m³: λ = 1/2, to rounding). The first
    /// fluid forces scale the warm-start forces by λ; the next ones, on a world already loaded,
    /// leave them as they are.
    #[test]
    fn the_first_fluid_forces_scale_the_warm_start_by_the_load_ratio() {
        let mut w = rod();
        w.gravity = Vec2::new(0.0, -9.81);
        w.broad.candidates.push(crate::pipeline::Candidate { key: crate::dynamics::ContactKey::DiskSegment { disk: 0, segment: 0 }, force_n: 2.0, force_t: -0.4 });
        let buoyancy: Vec<DiskForce> = w.disks.radius.iter().map(|r| DiskForce { drag: [0.0; 2], pressure: [0.0, 1000.0 * PI * r * r * 9.81] }).collect();
        set_fluid_forces(&mut w, &buoyancy);
        let lambda = load_ratio(&w).unwrap();
        assert!((lambda - 0.5).abs() < 1e-14, "λ = {lambda}");
        let c = w.broad.candidates[0];
        assert_eq!((c.force_n, c.force_t), (2.0 * lambda, -0.4 * lambda));
        set_fluid_forces(&mut w, &buoyancy);
        assert_eq!(w.broad.candidates[0].force_n, 2.0 * lambda);
    }
}
