//! One potential contact: its local frame, lever arms and local Delassus matrix.

use super::Bodies;
use crate::geometry::{cross, perp, Proximity, Vec2};
use serde::{Deserialize, Serialize};

/// Identity of a contact across steps (for warm starting): a disk against another disk
/// (`other` is a disk index, `other > disk`) or against a wall segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum ContactKey {
    DiskDisk { disk: u32, other: u32 },
    DiskSegment { disk: u32, segment: u32 },
}

/// A potential contact between body `a` and body `b`, normal `n` from `b` toward `a`,
/// tangent `t = n⊥`. Relative velocity U = H u:
///   U_n = (u_a − u_b)·n + ω_a (r_a × n) − ω_b (r_b × n),
///   U_t = (u_a − u_b)·t + ω_a (r_a × t) − ω_b (r_b × t),
/// with r_a, r_b the lever arms from each body's centre of mass to the contact point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    pub key: ContactKey,
    pub a: u32,
    pub b: u32,
    pub normal: Vec2,
    pub point: Vec2,
    /// Gap at the start of the step (m).
    pub gap: f64,
    /// The gap's share of the Signorini condition, U_n⁺ ≥ −closing_rate (m/s): g/Δt outside the
    /// tolerance band, set by the solver.
    pub closing_rate: f64,
    /// Coulomb coefficient of the material pair.
    pub mu: f64,
    /// r_a × n, r_a × t, r_b × n, r_b × t.
    pub an: f64,
    pub at: f64,
    pub bn: f64,
    pub bt: f64,
    /// Local Delassus matrix W = H M⁻¹ Hᵀ (symmetric: w_tn = w_nt), in (m/s)/(N·s/m).
    pub w_nn: f64,
    pub w_nt: f64,
    pub w_tt: f64,
    /// Accumulated impulse over the step, P = Δt (R_n, R_t) (N·s/m).
    pub impulse_n: f64,
    pub impulse_t: f64,
}

impl Contact {
    /// Builds the contact's local frame and its local Delassus matrix with the true lever arms:
    ///   W_nn = 1/m_a + 1/m_b + (r_a×n)²/I_a + (r_b×n)²/I_b,
    ///   W_nt = (r_a×n)(r_a×t)/I_a + (r_b×n)(r_b×t)/I_b,
    ///   W_tt = 1/m_a + 1/m_b + (r_a×t)²/I_a + (r_b×t)²/I_b   (Jean 1999; docs/design.md §2.3).
    pub fn new(key: ContactKey, a: usize, b: usize, p: &Proximity, mu: f64, bodies: &Bodies) -> Self {
        let n = p.normal;
        let t = perp(n);
        let ra = p.point - bodies.position[a];
        let rb = p.point - bodies.position[b];
        let (an, at, bn, bt) = (cross(ra, n), cross(ra, t), cross(rb, n), cross(rb, t));
        let (ima, imb) = (bodies.inv_mass[a], bodies.inv_mass[b]);
        let (iia, iib) = (bodies.inv_inertia[a], bodies.inv_inertia[b]);
        Self {
            key,
            a: a as u32,
            b: b as u32,
            normal: n,
            point: p.point,
            gap: p.gap,
            closing_rate: 0.0,
            mu,
            an,
            at,
            bn,
            bt,
            w_nn: ima + imb + iia * an * an + iib * bn * bn,
            w_nt: iia * an * at + iib * bn * bt,
            w_tt: ima + imb + iia * at * at + iib * bt * bt,
            impulse_n: 0.0,
            impulse_t: 0.0,
        }
    }

    /// Current relative velocity (U_n, U_t) at the contact point.
    #[inline]
    pub fn relative_velocity(&self, bodies: &Bodies) -> (f64, f64) {
        let (a, b) = (self.a as usize, self.b as usize);
        let du = bodies.velocity[a] - bodies.velocity[b];
        let t = perp(self.normal);
        let (wa, wb) = (bodies.omega[a], bodies.omega[b]);
        (
            du.dot(&self.normal) + wa * self.an - wb * self.bn,
            du.dot(&t) + wa * self.at - wb * self.bt,
        )
    }

    /// P ← P + (dP_n, dP_t), applied to both bodies ([`Contact::apply_impulse`]).
    #[inline]
    pub fn add_impulse(&mut self, bodies: &mut Bodies, dpn: f64, dpt: f64) {
        self.apply_impulse(bodies, dpn, dpt);
        self.impulse_n += dpn;
        self.impulse_t += dpt;
    }

    /// Applies the impulse increment (dP_n, dP_t) to both bodies: u_a += M_a⁻¹ H_aᵀ dP, u_b −= M_b⁻¹ H_bᵀ dP.
    #[inline]
    pub fn apply_impulse(&self, bodies: &mut Bodies, dpn: f64, dpt: f64) {
        let (a, b) = (self.a as usize, self.b as usize);
        let f = self.normal * dpn + perp(self.normal) * dpt;
        bodies.velocity[a] += f * bodies.inv_mass[a];
        bodies.omega[a] += bodies.inv_inertia[a] * (self.an * dpn + self.at * dpt);
        bodies.velocity[b] -= f * bodies.inv_mass[b];
        bodies.omega[b] -= bodies.inv_inertia[b] * (self.bn * dpn + self.bt * dpt);
    }
}
