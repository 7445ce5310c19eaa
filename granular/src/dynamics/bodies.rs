//! Plain arrays of rigid-body state, disks and segments (structure of arrays).

use crate::geometry::{rotate, Vec2};
use serde::{Deserialize, Serialize};

/// How a body moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BodyKind {
    /// A grain: integrated from forces and contact impulses.
    Dynamic,
    /// A wall or gate: infinite mass, moves at its prescribed velocity.
    Kinematic,
}

/// Rigid bodies in 2D. Index `k` is one body across all arrays.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Bodies {
    pub kind: Vec<BodyKind>,
    /// Centre of mass (m).
    pub position: Vec<Vec2>,
    /// Orientation of the body frame (rad, counter-clockwise from +x).
    pub angle: Vec<f64>,
    /// Velocity of the centre of mass (m/s).
    pub velocity: Vec<Vec2>,
    /// Angular velocity (rad/s).
    pub omega: Vec<f64>,
    /// Mass per unit depth (kg/m); 0 for kinematic bodies.
    pub mass: Vec<f64>,
    /// Moment of inertia about the centre of mass per unit depth (kg·m); 0 for kinematic bodies.
    pub inertia: Vec<f64>,
    /// 1/m, 0 for kinematic bodies.
    pub inv_mass: Vec<f64>,
    /// 1/I, 0 for kinematic bodies and for grains whose rotation is frozen.
    pub inv_inertia: Vec<f64>,
    /// Material index (into the friction table) of each body.
    pub material: Vec<u8>,
}

impl Bodies {
    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Appends a body and returns its index. `mass == 0` makes it kinematic.
    pub fn push(&mut self, position: Vec2, angle: f64, mass: f64, inertia: f64, material: u8) -> usize {
        let dynamic = mass > 0.0;
        self.kind.push(if dynamic { BodyKind::Dynamic } else { BodyKind::Kinematic });
        self.position.push(position);
        self.angle.push(angle);
        self.velocity.push(Vec2::zeros());
        self.omega.push(0.0);
        self.mass.push(mass);
        self.inertia.push(inertia);
        self.inv_mass.push(if dynamic { 1.0 / mass } else { 0.0 });
        self.inv_inertia.push(if dynamic && inertia > 0.0 { 1.0 / inertia } else { 0.0 });
        self.material.push(material);
        self.len() - 1
    }

    pub fn is_dynamic(&self, k: usize) -> bool {
        self.kind[k] == BodyKind::Dynamic
    }

    /// Freezes (or releases) the rotation of every dynamic body: 1/I = 0 makes ω immune to
    /// contact torques, which keeps a drawn orientation distribution during a preparation fall.
    pub fn set_rotation_frozen(&mut self, frozen: bool) {
        for k in 0..self.len() {
            if self.is_dynamic(k) {
                self.omega[k] = 0.0;
                self.inv_inertia[k] = if frozen || self.inertia[k] <= 0.0 { 0.0 } else { 1.0 / self.inertia[k] };
            }
        }
    }

    /// Kinetic energy per unit depth, Σ ½ m |u|² + ½ I ω² (J/m), of the dynamic bodies.
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.len())
            .filter(|&k| self.is_dynamic(k))
            .map(|k| 0.5 * self.mass[k] * self.velocity[k].norm_squared() + 0.5 * self.inertia[k] * self.omega[k].powi(2))
            .sum()
    }

    /// Total mass of the dynamic bodies (kg/m).
    pub fn dynamic_mass(&self) -> f64 {
        (0..self.len()).filter(|&k| self.is_dynamic(k)).map(|k| self.mass[k]).sum()
    }
}

/// Disks, each rigidly attached to one body.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Disks {
    pub body: Vec<u32>,
    /// Centre in the body frame (m).
    pub offset: Vec<Vec2>,
    pub radius: Vec<f64>,
    /// Centre in the world frame (m), kept in sync with the bodies by [`Disks::update_world`].
    pub world: Vec<Vec2>,
}

impl Disks {
    pub fn len(&self) -> usize {
        self.radius.len()
    }

    pub fn is_empty(&self) -> bool {
        self.radius.is_empty()
    }

    pub fn push(&mut self, body: usize, offset: Vec2, radius: f64, bodies: &Bodies) {
        self.body.push(body as u32);
        self.offset.push(offset);
        self.radius.push(radius);
        self.world.push(bodies.position[body] + rotate(offset, bodies.angle[body]));
    }

    /// x_i = x_k + R(θ_k) s_i for every disk; a centred disk (s_i = 0) skips the rotation.
    pub fn update_world(&mut self, bodies: &Bodies) {
        for i in 0..self.len() {
            let k = self.body[i] as usize;
            let s = self.offset[i];
            self.world[i] = if s.x == 0.0 && s.y == 0.0 {
                bodies.position[k]
            } else {
                bodies.position[k] + rotate(s, bodies.angle[k])
            };
        }
    }

    pub fn max_radius(&self) -> f64 {
        self.radius.iter().copied().fold(0.0, f64::max)
    }

    pub fn min_radius(&self) -> f64 {
        self.radius.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

/// Wall segments, each attached (without rotation) to a kinematic body.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Segments {
    pub body: Vec<u32>,
    /// End points relative to the body position (m).
    pub start: Vec<Vec2>,
    pub end: Vec<Vec2>,
    /// Whether the segment takes part in contact detection (a removed gate does not).
    pub active: Vec<bool>,
}

impl Segments {
    pub fn len(&self) -> usize {
        self.body.len()
    }

    pub fn is_empty(&self) -> bool {
        self.body.is_empty()
    }

    pub fn push(&mut self, body: usize, start: Vec2, end: Vec2) -> usize {
        self.body.push(body as u32);
        self.start.push(start);
        self.end.push(end);
        self.active.push(true);
        self.len() - 1
    }

    /// World end points of segment `s`.
    pub fn world(&self, s: usize, bodies: &Bodies) -> (Vec2, Vec2) {
        let x = bodies.position[self.body[s] as usize];
        (x + self.start[s], x + self.end[s])
    }
}
