//! Narrow phase: gap, normal and contact point between a disk and another disk or a segment.

use super::Vec2;

/// Closest-approach data between two shapes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// Signed distance between the surfaces (m); negative means interpenetration.
    pub gap: f64,
    /// Unit normal pointing from the second shape toward the first.
    pub normal: Vec2,
    /// Contact point: midway between the two closest surface points (m).
    pub point: Vec2,
}

/// Disk `a` (centre `xa`, radius `ra`) against disk `b`:
/// g = |x_a − x_b| − r_a − r_b, n = (x_a − x_b)/|x_a − x_b|.
#[inline]
pub fn disk_disk(xa: Vec2, ra: f64, xb: Vec2, rb: f64) -> Proximity {
    let d = xa - xb;
    let dist = d.norm();
    // Coincident centres have no defined normal; any unit vector is a valid choice.
    let normal = if dist > 0.0 { d / dist } else { Vec2::new(0.0, 1.0) };
    let gap = dist - ra - rb;
    Proximity { gap, normal, point: xa - normal * (ra + 0.5 * gap) }
}

/// Disk (centre `x`, radius `r`) against segment `[p0, p1]`. The closest point of the segment
/// is the clamped projection, so beyond the segment's ends the end points act as radius-0 disks.
#[inline]
pub fn disk_segment(x: Vec2, r: f64, p0: Vec2, p1: Vec2) -> Proximity {
    let e = p1 - p0;
    let len2 = e.norm_squared();
    let s = if len2 > 0.0 { ((x - p0).dot(&e) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let closest = p0 + e * s;
    let p = disk_disk(x, r, closest, 0.0);
    // For a disk centre lying exactly on the segment, take the segment's left normal.
    if (x - closest).norm_squared() == 0.0 && len2 > 0.0 {
        let n = super::perp(e / len2.sqrt());
        return Proximity { gap: -r, normal: n, point: x - n * (0.5 * r) };
    }
    p
}
