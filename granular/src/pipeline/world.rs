//! The granular world and its time step (Moreau–Jean, docs/design.md §2.2):
//! free velocity → detection → contact solve → symplectic Euler update.

use super::{BroadPhase, SubstepForces};
use crate::dynamics::{solve_contacts, Bodies, Contact, ContactKey, Disks, Segments, SolverSettings};
use crate::geometry::{disk_disk, disk_segment, Vec2};
use serde::{Deserialize, Serialize};

/// Coulomb coefficients per pair of materials (symmetric, indexed by material id).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrictionTable {
    n: usize,
    mu: Vec<f64>,
}

impl FrictionTable {
    /// Table for `n` materials, all pairs frictionless.
    pub fn new(n: usize) -> Self {
        Self { n, mu: vec![0.0; n * n] }
    }

    pub fn set(&mut self, a: u8, b: u8, mu: f64) {
        let (a, b) = (a as usize, b as usize);
        self.mu[a * self.n + b] = mu;
        self.mu[b * self.n + a] = mu;
    }

    #[inline]
    pub fn get(&self, a: u8, b: u8) -> f64 {
        self.mu[a as usize * self.n + b as usize]
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldSettings {
    pub solver: SolverSettings,
    /// Pairs with a gap below this are potential contacts of the step (m).
    pub alert_distance: f64,
    /// A sub-step whose contact solve does not converge is redone as two half steps, at most
    /// this many times in a row.
    pub max_halvings: u32,
    /// Sub-step rule: no point of a grain moves more than this fraction of the smallest radius
    /// per sub-step (docs/design.md §2.5; 1/8 by default).
    pub max_displacement_fraction: f64,
    /// Lower bound on the number of sub-steps per call of [`World::advance`].
    pub min_substeps: u32,
}

/// Where the contact solve of each sub-step of an advance starts from.
pub enum Warm<'a> {
    /// The forces of the previous sub-step (docs/design.md §2.2 step 3).
    Previous,
    /// The same, and each sub-step's final forces are recorded here.
    Record(&'a mut SubstepForces),
    /// Sub-step i starts from the forces recorded at sub-step i of another advance from the
    /// same state (the prediction of the predictor–corrector), where it has them.
    From(&'a SubstepForces),
}

/// Counters accumulated over the world's life.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// Accepted sub-steps (after retries).
    pub sub_steps: u64,
    /// Local contact solves (Gauss–Seidel work).
    pub local_solves: u64,
    /// Sub-steps redone as two half steps because their solve did not converge.
    pub retries: u64,
    /// Sub-steps accepted without convergence (the smallest allowed step still failed).
    pub unconverged: u64,
    /// Largest interpenetration seen at the start of a sub-step (m, ≥ 0).
    pub max_penetration: f64,
}

/// Everything the granular solver evolves; plain data, serialisable for checkpoints.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct World {
    pub bodies: Bodies,
    pub disks: Disks,
    pub segments: Segments,
    pub friction: FrictionTable,
    /// Gravitational acceleration (m/s²).
    pub gravity: Vec2,
    pub settings: WorldSettings,
    pub broad: BroadPhase,
    /// Contacts of the last accepted sub-step, with their impulses.
    pub contacts: Vec<Contact>,
    /// Duration of the last accepted sub-step (s), to turn impulses into forces.
    pub last_dt: f64,
    pub time: f64,
    pub stats: StepStats,
    /// Force (N/m) and torque (N·m/m) on each body from outside the contact problem, held
    /// constant over the sub-steps of a coupled step (the fluid's); empty when there is none.
    pub external_force: Vec<Vec2>,
    pub external_torque: Vec<f64>,
}

impl World {
    pub fn new(bodies: Bodies, disks: Disks, segments: Segments, friction: FrictionTable, gravity: Vec2, settings: WorldSettings) -> Self {
        let margin = settings.alert_distance;
        Self {
            bodies,
            disks,
            segments,
            friction,
            gravity,
            settings,
            broad: BroadPhase::new(margin),
            contacts: Vec::new(),
            last_dt: 0.0,
            time: 0.0,
            stats: StepStats::default(),
            external_force: Vec::new(),
            external_torque: Vec::new(),
        }
    }

    /// Advances by `dt` in n_sub = max(n_min, ⌈v_max (Δt) / (f r_min)⌉) equal sub-steps, where
    /// v_max bounds the speed of every disk point over the step (docs/design.md §2.5). Returns n_sub.
    pub fn advance(&mut self, dt: f64) -> u32 {
        self.advance_warm(dt, Warm::Previous)
    }

    /// [`World::advance`] with the sub-steps' warm starts given by `warm`.
    pub fn advance_warm(&mut self, dt: f64, mut warm: Warm) -> u32 {
        let step_limit = self.settings.max_displacement_fraction * self.disks.min_radius();
        let v_max = self.max_point_speed() + self.gravity.norm() * dt;
        let n = ((v_max * dt / step_limit).ceil() as u32).max(self.settings.min_substeps).max(1);
        let h = dt / n as f64;
        let end = self.time + dt;
        if let Warm::Record(record) = &mut warm {
            record.clear();
        }
        for i in 0..n as usize {
            if let Warm::From(record) = &warm {
                record.warm_start(i, &mut self.broad.candidates);
            }
            self.substep(h, 0);
            if let Warm::Record(record) = &mut warm {
                record.record(&self.broad.candidates);
            }
        }
        // The step ends at exactly t + Δt, not at the sum of its sub-steps (which rounds
        // differently): a coupled fluid that adds the same Δt stays at the same time, bit for bit.
        self.time = end;
        n
    }

    /// Largest |u_k| + |ω_k| ρ_k over dynamic bodies, ρ_k the reach of body k's disks.
    fn max_point_speed(&self) -> f64 {
        (0..self.disks.len())
            .map(|i| {
                let k = self.disks.body[i] as usize;
                let reach = self.disks.offset[i].norm() + self.disks.radius[i];
                self.bodies.velocity[k].norm() + self.bodies.omega[k].abs() * reach
            })
            .fold(0.0, f64::max)
    }

    /// One Moreau–Jean sub-step; redone as two half steps if its solve does not converge.
    fn substep(&mut self, dt: f64, depth: u32) {
        self.detect(dt);
        let velocity0 = self.bodies.velocity.clone();
        let omega0 = self.bodies.omega.clone();
        self.free_velocity(dt);
        let report = solve_contacts(&mut self.contacts, &mut self.bodies, dt, &self.settings.solver);
        self.stats.local_solves += report.local_solves;
        if !report.converged && depth < self.settings.max_halvings {
            self.stats.retries += 1;
            self.bodies.velocity = velocity0;
            self.bodies.omega = omega0;
            self.substep(0.5 * dt, depth + 1);
            self.substep(0.5 * dt, depth + 1);
            return;
        }
        if !report.converged {
            self.stats.unconverged += 1;
        }
        self.store_forces(dt);
        self.integrate(dt);
        self.last_dt = dt;
        self.stats.sub_steps += 1;
    }

    /// Detection: refresh the Verlet list if needed, then keep the candidates whose gap is
    /// below the alert distance as this step's contacts, warm-started with P = R_prev Δt.
    pub fn detect(&mut self, dt: f64) {
        if self.broad.needs_rebuild(&self.disks, &self.segments, &self.bodies) {
            self.broad.rebuild(&self.disks, &self.segments, &self.bodies, self.settings.alert_distance);
        }
        self.contacts.clear();
        let alert = self.settings.alert_distance;
        for cand in &self.broad.candidates {
            let (p, a, b) = match cand.key {
                ContactKey::DiskDisk { disk, other } => {
                    let (i, j) = (disk as usize, other as usize);
                    let p = disk_disk(self.disks.world[i], self.disks.radius[i], self.disks.world[j], self.disks.radius[j]);
                    (p, self.disks.body[i] as usize, self.disks.body[j] as usize)
                }
                ContactKey::DiskSegment { disk, segment } => {
                    let (i, s) = (disk as usize, segment as usize);
                    let (p0, p1) = self.segments.world(s, &self.bodies);
                    let p = disk_segment(self.disks.world[i], self.disks.radius[i], p0, p1);
                    (p, self.disks.body[i] as usize, self.segments.body[s] as usize)
                }
            };
            if p.gap >= alert {
                continue;
            }
            self.stats.max_penetration = self.stats.max_penetration.max(-p.gap);
            let mu = self.friction.get(self.bodies.material[a], self.bodies.material[b]);
            let mut c = Contact::new(cand.key, a, b, &p, mu, &self.bodies);
            c.impulse_n = cand.force_n * dt;
            c.impulse_t = cand.force_t * dt;
            self.contacts.push(c);
        }
    }

    /// u_free = u + Δt (g + F_ext/m), ω_free = ω + Δt T_ext/I for dynamic bodies (kinematic
    /// bodies keep their prescribed velocity).
    pub fn free_velocity(&mut self, dt: f64) {
        let b = &mut self.bodies;
        for k in 0..b.len() {
            if b.is_dynamic(k) {
                b.velocity[k] += self.gravity * dt;
            }
        }
        for (k, (force, torque)) in self.external_force.iter().zip(&self.external_torque).enumerate() {
            b.velocity[k] += force * (b.inv_mass[k] * dt);
            b.omega[k] += torque * b.inv_inertia[k] * dt;
        }
    }

    /// Writes the step's contact forces R = P/Δt back to the candidate list (zero for pairs not
    /// in contact).
    fn store_forces(&mut self, dt: f64) {
        let mut ci = 0;
        for cand in self.broad.candidates.iter_mut() {
            if ci < self.contacts.len() && self.contacts[ci].key == cand.key {
                cand.force_n = self.contacts[ci].impulse_n / dt;
                cand.force_t = self.contacts[ci].impulse_t / dt;
                ci += 1;
            } else {
                cand.force_n = 0.0;
                cand.force_t = 0.0;
            }
        }
    }

    /// Per body, its contacts whose gap at the start of the last sub-step was within the solver
    /// tolerance (touching, held by the contact law).
    pub fn touching_contacts(&self) -> Vec<u32> {
        let mut count = vec![0; self.bodies.len()];
        for c in self.contacts.iter().filter(|c| c.gap <= self.settings.solver.tolerance) {
            count[c.a as usize] += 1;
            count[c.b as usize] += 1;
        }
        count
    }

    /// Symplectic Euler with the post-contact velocities: x ← x + Δt u⁺, θ ← θ + Δt ω⁺.
    fn integrate(&mut self, dt: f64) {
        for k in 0..self.bodies.len() {
            self.bodies.position[k] += self.bodies.velocity[k] * dt;
            self.bodies.angle[k] += self.bodies.omega[k] * dt;
        }
        self.disks.update_world(&self.bodies);
        self.time += dt;
    }
}

impl World {
    /// A world with no bodies yet.
    pub fn empty(friction: FrictionTable, gravity: Vec2, settings: WorldSettings) -> Self {
        Self::new(Bodies::default(), Disks::default(), Segments::default(), friction, gravity, settings)
    }

    /// Adds a rigid grain made of `disks` (centre in the grain's own frame, radius), of density
    /// `rho` (kg/m³), whose frame is placed at `origin` with angle `angle`. The body's position is
    /// its centre of mass. Returns the body index.
    pub fn add_grain(&mut self, origin: Vec2, angle: f64, disks: &[(Vec2, f64)], rho: f64, material: u8) -> usize {
        let props = crate::geometry::MassProperties::of_disks(disks, rho);
        let centre = origin + crate::geometry::rotate(props.centre, angle);
        let k = self.bodies.push(centre, angle, props.mass, props.inertia, material);
        for &(x, r) in disks {
            self.disks.push(k, x - props.centre, r, &self.bodies);
        }
        self.broad.invalidate();
        k
    }

    /// Adds a wall segment [p0, p1] on a kinematic body of its own (at rest until its velocity is
    /// set). Returns the segment index.
    pub fn add_wall(&mut self, p0: Vec2, p1: Vec2, material: u8) -> usize {
        let mid = 0.5 * (p0 + p1);
        let k = self.bodies.push(mid, 0.0, 0.0, 0.0, material);
        self.broad.invalidate();
        self.segments.push(k, p0 - mid, p1 - mid)
    }

    /// Takes segment `s` out of contact detection (a gate removed at once).
    pub fn remove_segment(&mut self, s: usize) {
        self.segments.active[s] = false;
        self.broad.invalidate();
    }
}

/// When a run of steps stops ([`World::advance_until_rest`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RestCriterion {
    /// Control step (s).
    pub dt: f64,
    /// At rest when the kinetic energy per unit mass is below this (J/kg)…
    pub rest_energy: f64,
    /// …after at least this long (s)…
    pub min_duration: f64,
    /// …or stop anyway after this long (s).
    pub max_duration: f64,
}

impl World {
    /// Kinetic energy per unit mass of the grains (J/kg).
    pub fn specific_kinetic_energy(&self) -> f64 {
        self.bodies.kinetic_energy() / self.bodies.dynamic_mass().max(f64::MIN_POSITIVE)
    }

    /// Advances in control steps until at rest or out of time, calling `on_step` after each step
    /// (an error from it stops the run). Returns whether rest was reached.
    pub fn advance_until_rest<E>(&mut self, c: &RestCriterion, mut on_step: impl FnMut(&World) -> Result<(), E>) -> Result<bool, E> {
        let start = self.time;
        loop {
            self.advance(c.dt);
            on_step(self)?;
            if let Some(rest) = c.stop(self.time - start, self.specific_kinetic_energy()) {
                return Ok(rest);
            }
        }
    }
}

impl RestCriterion {
    /// After `elapsed` seconds with kinetic energy `energy` per unit mass (J/kg): `Some(true)` at
    /// rest, `Some(false)` out of time, `None` to go on.
    pub fn stop(&self, elapsed: f64, energy: f64) -> Option<bool> {
        if elapsed >= self.min_duration && energy < self.rest_energy {
            Some(true)
        } else if elapsed >= self.max_duration - 0.5 * self.dt {
            Some(false)
        } else {
            None
        }
    }
}
