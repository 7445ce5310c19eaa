//! Exact area of the intersection of a disk with a triangle, by the standard decomposition of a
//! polygon into the triangles (centre, edge): area(D ∩ P) = Σ_edges ±area(D ∩ △(c, a, b)),
//! each term made of straight triangles (chord parts inside the circle) and circular sectors
//! (parts outside it). No quadrature: exact up to round-off.

/// Area (m²) of the disk of centre `centre` and radius `radius` intersected with the
/// counter-clockwise triangle `corners`: Σ_k S(a_k − c, a_{k+1} − c) with S of
/// [`signed_sector_triangle`].
pub fn disk_triangle_area(centre: [f64; 2], radius: f64, corners: [[f64; 2]; 3]) -> f64 {
    let rel = corners.map(|p| [p[0] - centre[0], p[1] - centre[1]]);
    (0..3).map(|k| signed_sector_triangle(rel[k], rel[(k + 1) % 3], radius)).sum::<f64>().max(0.0)
}

/// Signed area of the disk |x| ≤ r intersected with the triangle (0, a, b) (positive when
/// a → b turns counter-clockwise about 0). The segment a → b is cut where it crosses the circle
/// (roots of |a + t (b − a)|² = r² in (0, 1)); a piece inside the circle contributes the
/// triangle ½ (p × q), a piece outside the sector ½ r² ∠(p, q).
fn signed_sector_triangle(a: [f64; 2], b: [f64; 2], r: f64) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let dd = dot(d, d);
    let mut cuts = [0.0, 1.0, 1.0, 1.0];
    let mut n = 1;
    if dd > 0.0 {
        // |a + t d|² = r²: dd t² + 2 (a·d) t + |a|² − r² = 0.
        let half_b = dot(a, d);
        let disc = half_b * half_b - dd * (dot(a, a) - r * r);
        if disc > 0.0 {
            let root = disc.sqrt();
            for t in [(-half_b - root) / dd, (-half_b + root) / dd] {
                if t > 0.0 && t < 1.0 {
                    cuts[n] = t;
                    n += 1;
                }
            }
        }
    }
    cuts[n] = 1.0;
    let at = |t: f64| [a[0] + t * d[0], a[1] + t * d[1]];
    (0..n)
        .map(|k| {
            let (p, q) = (at(cuts[k]), at(cuts[k + 1]));
            let mid = at(0.5 * (cuts[k] + cuts[k + 1]));
            if dot(mid, mid) <= r * r {
                0.5 * cross(p, q)
            } else {
                0.5 * r * r * cross(p, q).atan2(dot(p, q))
            }
        })
        .sum()
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const BIG: [[f64; 2]; 3] = [[-10.0, -10.0], [10.0, -10.0], [0.0, 10.0]];

    /// Round-off of a sum of a few terms of size r²: 1e-14 relative.
    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-14 * b.abs().max(1.0)
    }

    #[test]
    fn a_disk_inside_the_triangle_counts_whole() {
        let (r, c) = (0.7, [0.3, -0.2]);
        assert!(close(disk_triangle_area(c, r, BIG), PI * r * r));
    }

    #[test]
    fn a_triangle_inside_the_disk_counts_whole() {
        let tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(close(disk_triangle_area([0.2, 0.2], 5.0, tri), 0.5));
    }

    #[test]
    fn a_disk_centred_on_a_right_angle_counts_a_quarter() {
        let tri = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];
        let r = 1.3;
        assert!(close(disk_triangle_area([0.0, 0.0], r, tri), PI * r * r / 4.0));
    }

    #[test]
    fn a_straight_edge_cuts_off_a_circular_segment() {
        // Edge y = −10 of BIG; centre at height h above it: the part below the line is the
        // circular segment r² acos(h/r) − h √(r² − h²).
        let r = 1.0f64;
        for h in [0.0f64, 0.25, 0.5, 0.99, -0.5] {
            let segment = r * r * (h / r).acos() - h * (r * r - h * h).sqrt();
            let area = disk_triangle_area([0.0, -10.0 + h], r, BIG);
            assert!(close(area, PI * r * r - segment), "h = {h}: {area} vs {}", PI * r * r - segment);
        }
    }

    #[test]
    fn a_disk_away_from_the_triangle_counts_nothing() {
        assert_eq!(disk_triangle_area([30.0, 0.0], 1.0, BIG), 0.0);
        // Near a vertex but outside every edge's half-plane combination.
        let tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(disk_triangle_area([-0.8, -0.8], 1.0, tri).abs() < 1e-15);
    }

    #[test]
    fn agrees_with_monte_carlo() {
        // N uniform points in the disk's bounding square; the estimate of the area fraction q
        // has standard deviation √(q (1 − q) / N) · (2r)²: demand 5 standard deviations.
        let tri = [[0.0, 0.0], [1.0, 0.2], [0.3, 0.9]];
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for (centre, r) in [([0.5, 0.4], 0.35), ([0.05, 0.05], 0.3), ([1.0, 0.2], 0.5), ([0.4, 0.55], 0.2)] {
            let n = 400_000;
            let inside = |p: [f64; 2]| (0..3).all(|k| cross([tri[(k + 1) % 3][0] - tri[k][0], tri[(k + 1) % 3][1] - tri[k][1]], [p[0] - tri[k][0], p[1] - tri[k][1]]) >= 0.0);
            let mut hits = 0usize;
            for _ in 0..n {
                let p = [centre[0] + r * (2.0 * uniform() - 1.0), centre[1] + r * (2.0 * uniform() - 1.0)];
                if (p[0] - centre[0]).hypot(p[1] - centre[1]) <= r && inside(p) {
                    hits += 1;
                }
            }
            let box_area = 4.0 * r * r;
            let q = hits as f64 / n as f64;
            let estimate = q * box_area;
            let sigma = (q * (1.0 - q) / n as f64).sqrt() * box_area;
            let exact = disk_triangle_area(centre, r, tri);
            assert!((exact - estimate).abs() <= 5.0 * sigma, "centre {centre:?}, r {r}: exact {exact}, Monte Carlo {estimate} ± {sigma}");
        }
    }
}
