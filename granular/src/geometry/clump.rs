//! Mass properties of rigid clumps of disks (per unit depth, 2D).

use super::Vec2;
use std::f64::consts::PI;

/// Mass, centre of mass and moment of inertia of a rigid clump of disks of one density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    /// kg/m (mass per unit depth).
    pub mass: f64,
    /// Centre of mass in the frame the disk centres were given in (m).
    pub centre: Vec2,
    /// Moment of inertia about the centre of mass, kg·m²/m.
    pub inertia: f64,
}

impl MassProperties {
    /// Clump of disks `(centre, radius)` with density `rho` (kg/m³), each disk of area π r²:
    /// m = Σ m_i, x_G = Σ m_i x_i / m, I = Σ m_i (r_i²/2 + |x_i − x_G|²) (docs/design.md §2.1).
    /// Overlaps between the disks of one clump are not subtracted (touching disks do not overlap).
    pub fn of_disks(disks: &[(Vec2, f64)], rho: f64) -> Self {
        let masses: Vec<f64> = disks.iter().map(|&(_, r)| rho * PI * r * r).collect();
        let mass: f64 = masses.iter().sum();
        let centre = disks
            .iter()
            .zip(&masses)
            .fold(Vec2::zeros(), |acc, (&(x, _), &m)| acc + x * m)
            / mass;
        let inertia = disks
            .iter()
            .zip(&masses)
            .map(|(&(x, r), &m)| m * (0.5 * r * r + (x - centre).norm_squared()))
            .sum();
        Self { mass, centre, inertia }
    }
}

/// Offsets (body frame, along +x) of `n` collinear touching disks of radius `r`, centred on
/// the clump's centre of mass: x_i = (2i − (n − 1)) r.
pub fn collinear_clump(n: usize, r: f64) -> Vec<Vec2> {
    (0..n)
        .map(|i| Vec2::new((2.0 * i as f64 - (n as f64 - 1.0)) * r, 0.0))
        .collect()
}
