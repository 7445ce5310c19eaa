//! Shapes and their mass properties: disks, clumps of disks, wall segments,
//! and the narrow-phase gap functions between them.

mod clump;
mod narrow;

pub use clump::{collinear_clump, MassProperties};
pub use narrow::{disk_disk, disk_segment, Proximity};

/// 2D vector in metres (or metres per second, newtons… as the context says).
pub type Vec2 = nalgebra::Vector2<f64>;

/// Rotates `v` by the angle `theta` (rad), counter-clockwise.
#[inline]
pub fn rotate(v: Vec2, theta: f64) -> Vec2 {
    let (s, c) = theta.sin_cos();
    Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// z-component of the 2D cross product `a × b`.
#[inline]
pub fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// `n` rotated by +90°: the contact tangent `t` paired with normal `n`.
#[inline]
pub fn perp(n: Vec2) -> Vec2 {
    Vec2::new(-n.y, n.x)
}
