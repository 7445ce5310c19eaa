//! Point location on the fluid mesh with a uniform bucket grid: every cell lists, in increasing
//! order, the triangles whose (slightly widened) bounding box overlaps it. A query tests only
//! the triangles of its cell, in that order, so it returns the same triangle as a linear search
//! of the whole mesh ([`Mesh::locate`]): the lowest-numbered triangle containing the point.

use crate::mesh::Mesh;

/// Barycentric coordinates may be this far below zero for a point to count as inside
/// (points on shared edges, round-off), as in [`Mesh::locate`].
const INSIDE_TOLERANCE: f64 = 1e-12;

/// How far inside its hint a point must be for [`Locator::locate_near`] to keep it: 10⁻⁶ of the
/// triangle's heights from every edge, where a neighbour would accept it only if it were 10⁶
/// times larger (its tolerance is [`INSIDE_TOLERANCE`] of its own heights).
const HINT_MARGIN: f64 = 1e-6;

/// The triangle containing a point and the point's barycentric coordinates (the values of the
/// three P1 shape functions there).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Location {
    pub triangle: usize,
    pub barycentric: [f64; 3],
}

/// Bucket grid over the mesh's bounding box, about one cell per triangle.
#[derive(Clone, Debug)]
pub struct Locator {
    corners: Vec<[[f64; 2]; 3]>,
    origin: [f64; 2],
    cell: [f64; 2],
    cells: [usize; 2],
    /// Cell c lists `members[start[c]..start[c + 1]]` (compressed rows).
    start: Vec<usize>,
    members: Vec<u32>,
}

impl Locator {
    /// Buckets the triangles of `mesh`: cell size √(|box| / n_triangles), each triangle in every
    /// cell its bounding box (widened by 1e-9 of its size, more than [`INSIDE_TOLERANCE`]
    /// allows a point to stray) overlaps.
    pub fn new(mesh: &Mesh) -> Self {
        let corners: Vec<[[f64; 2]; 3]> = mesh.triangles.iter().map(|t| t.map(|i| mesh.nodes[i as usize])).collect();
        let (lo, hi) = bounds(mesh.nodes.iter().copied());
        let extent = [(hi[0] - lo[0]).max(f64::MIN_POSITIVE), (hi[1] - lo[1]).max(f64::MIN_POSITIVE)];
        let side = (extent[0] * extent[1] / corners.len().max(1) as f64).sqrt();
        let cells = extent.map(|e| ((e / side).ceil() as usize).clamp(1, 1 << 12));
        let cell = [extent[0] / cells[0] as f64, extent[1] / cells[1] as f64];
        let mut locator = Self { corners, origin: lo, cell, cells, start: vec![0; cells[0] * cells[1] + 1], members: Vec::new() };
        let ranges: Vec<[[usize; 2]; 2]> = locator.corners.iter().map(|c| {
            let (a, b) = bounds(c.iter().copied());
            let margin = 1e-9 * (b[0] - a[0]).max(b[1] - a[1]);
            locator.cell_range([a[0] - margin, a[1] - margin], [b[0] + margin, b[1] + margin])
        }).collect();
        for r in &ranges {
            for j in r[1][0]..=r[1][1] {
                for i in r[0][0]..=r[0][1] {
                    locator.start[j * cells[0] + i + 1] += 1;
                }
            }
        }
        for c in 0..cells[0] * cells[1] {
            locator.start[c + 1] += locator.start[c];
        }
        let mut fill = locator.start.clone();
        locator.members = vec![0; locator.start[cells[0] * cells[1]]];
        for (t, r) in ranges.iter().enumerate() {
            for j in r[1][0]..=r[1][1] {
                for i in r[0][0]..=r[0][1] {
                    let c = j * cells[0] + i;
                    locator.members[fill[c]] = t as u32;
                    fill[c] += 1;
                }
            }
        }
        locator
    }

    /// Corner coordinates of triangle `t` (m).
    pub fn corners(&self, t: usize) -> [[f64; 2]; 3] {
        self.corners[t]
    }

    /// The lowest-numbered triangle containing `x` (barycentric coordinates λ_k ≥ −1e-12, with
    /// λ₁, λ₂ from Cramer's rule and λ₀ = 1 − λ₁ − λ₂ so that they sum to one exactly), or
    /// `None` if `x` is outside the mesh or not finite.
    pub fn locate(&self, x: [f64; 2]) -> Option<Location> {
        let f = [(x[0] - self.origin[0]) / self.cell[0], (x[1] - self.origin[1]) / self.cell[1]];
        if !(0..2).all(|d| f[d] >= -1e-9 && f[d] <= self.cells[d] as f64 + 1e-9) {
            return None;
        }
        let c = (f[1] as usize).min(self.cells[1] - 1) * self.cells[0] + (f[0] as usize).min(self.cells[0] - 1);
        self.members[self.start[c]..self.start[c + 1]].iter().find_map(|&t| {
            let barycentric = barycentric(self.corners[t as usize], x);
            barycentric.iter().all(|&l| l >= -INSIDE_TOLERANCE).then_some(Location { triangle: t as usize, barycentric })
        })
    }

    /// [`Locator::locate`], first trying triangle `hint` (where the point was last found): a
    /// point inside it with every barycentric coordinate above [`HINT_MARGIN`] lies in no other
    /// triangle of a conforming mesh, not even within [`INSIDE_TOLERANCE`], so the answer is the
    /// same, bit for bit.
    pub fn locate_near(&self, x: [f64; 2], hint: Option<usize>) -> Option<Location> {
        if let Some(t) = hint.filter(|&t| t < self.corners.len()) {
            let barycentric = barycentric(self.corners[t], x);
            if barycentric.iter().all(|&l| l > HINT_MARGIN) {
                return Some(Location { triangle: t, barycentric });
            }
        }
        self.locate(x)
    }

    /// Appends to `out`, sorted and without repeats, the triangles whose bounding boxes may
    /// overlap the box [lo, hi] (a superset of the triangles the box overlaps).
    pub fn triangles_near(&self, lo: [f64; 2], hi: [f64; 2], out: &mut Vec<u32>) {
        let start = out.len();
        let r = self.cell_range(lo, hi);
        for j in r[1][0]..=r[1][1] {
            for i in r[0][0]..=r[0][1] {
                let c = j * self.cells[0] + i;
                out.extend_from_slice(&self.members[self.start[c]..self.start[c + 1]]);
            }
        }
        out[start..].sort_unstable();
        let mut kept = start;
        for k in start..out.len() {
            if kept == start || out[k] != out[kept - 1] {
                out[kept] = out[k];
                kept += 1;
            }
        }
        out.truncate(kept);
    }

    /// Inclusive cell index ranges [[i_lo, i_hi], [j_lo, j_hi]] covering the box, clamped to the grid.
    fn cell_range(&self, lo: [f64; 2], hi: [f64; 2]) -> [[usize; 2]; 2] {
        std::array::from_fn(|d| {
            let index = |x: f64| (((x - self.origin[d]) / self.cell[d]).floor().max(0.0) as usize).min(self.cells[d] - 1);
            [index(lo[d]), index(hi[d])]
        })
    }
}

/// Barycentric coordinates of `x` in the triangle (a, b, c): λ₁ = (x − a) × (c − a) / D,
/// λ₂ = (b − a) × (x − a) / D with D = (b − a) × (c − a), λ₀ = 1 − λ₁ − λ₂.
pub fn barycentric([a, b, c]: [[f64; 2]; 3], x: [f64; 2]) -> [f64; 3] {
    let det = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    let l1 = ((x[0] - a[0]) * (c[1] - a[1]) - (x[1] - a[1]) * (c[0] - a[0])) / det;
    let l2 = ((b[0] - a[0]) * (x[1] - a[1]) - (b[1] - a[1]) * (x[0] - a[0])) / det;
    [1.0 - l1 - l2, l1, l2]
}

fn bounds(points: impl Iterator<Item = [f64; 2]>) -> ([f64; 2], [f64; 2]) {
    points.fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::rectangle;

    /// A rectangle mesh with its interior nodes jittered (so that triangles are not aligned with
    /// the grid) and triangle order shuffled.
    fn jittered_mesh() -> Mesh {
        let mut mesh = rectangle([-1.0, 0.5], 3.0, 2.0, 17, 11);
        let mut seed = 12345u64;
        let mut next = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for (k, p) in mesh.nodes.iter_mut().enumerate() {
            let (i, j) = (k % 18, k / 18);
            if i > 0 && i < 17 && j > 0 && j < 11 {
                p[0] += 0.25 * (3.0 / 17.0) * (next() - 0.5);
                p[1] += 0.25 * (2.0 / 11.0) * (next() - 0.5);
            }
        }
        let n = mesh.triangles.len();
        for k in (1..n).rev() {
            mesh.triangles.swap(k, (next() * (k + 1) as f64) as usize % (k + 1));
        }
        mesh
    }

    #[test]
    fn agrees_with_a_linear_search() {
        let mesh = jittered_mesh();
        let locator = Locator::new(&mesh);
        let mut points: Vec<[f64; 2]> = Vec::new();
        for i in 0..=120 {
            for j in 0..=90 {
                points.push([-1.2 + 3.4 * i as f64 / 120.0, 0.3 + 2.4 * j as f64 / 90.0]);
            }
        }
        // Nodes and edge midpoints: on shared edges, where the lowest index must win.
        points.extend(mesh.nodes.iter().copied());
        points.extend(mesh.triangles.iter().map(|t| [0.5 * (mesh.nodes[t[0] as usize][0] + mesh.nodes[t[1] as usize][0]), 0.5 * (mesh.nodes[t[0] as usize][1] + mesh.nodes[t[1] as usize][1])]));
        let mut outside = 0;
        for x in points {
            let fast = locator.locate(x);
            let slow = mesh.locate(x);
            assert_eq!(fast.map(|l| l.triangle), slow.map(|s| s.0), "at {x:?}");
            if let (Some(f), Some(s)) = (fast, slow) {
                for k in 0..3 {
                    assert!((f.barycentric[k] - s.1[k]).abs() < 1e-15);
                }
            } else {
                outside += 1;
            }
        }
        assert!(outside > 0, "the sample covers points outside the mesh");
        assert!(locator.locate([f64::NAN, 1.0]).is_none());
    }

    #[test]
    fn a_hint_never_changes_the_answer() {
        // Every point of the grid, nodes and edge midpoints, located from every hint of a
        // sample (the right triangle, its neighbours, far ones, none, one out of range): the
        // same triangle and barycentric coordinates, bit for bit, as without a hint.
        let mesh = jittered_mesh();
        let locator = Locator::new(&mesh);
        let mut points: Vec<[f64; 2]> = (0..=60).flat_map(|i| (0..=45).map(move |j| [-1.1 + 3.2 * i as f64 / 60.0, 0.4 + 2.2 * j as f64 / 45.0])).collect();
        points.extend(mesh.nodes.iter().copied());
        points.extend(mesh.triangles.iter().map(|t| [0.5 * (mesh.nodes[t[0] as usize][0] + mesh.nodes[t[2] as usize][0]), 0.5 * (mesh.nodes[t[0] as usize][1] + mesh.nodes[t[2] as usize][1])]));
        let n = mesh.triangles.len();
        let mut kept = 0;
        for x in points {
            let plain = locator.locate(x);
            let right = plain.map(|l| l.triangle);
            for hint in [right, right.map(|t| (t + 1) % n), right.map(|t| (t + n - 1) % n), Some(0), Some(n / 2), None, Some(n + 3)] {
                assert_eq!(locator.locate_near(x, hint), plain, "at {x:?} from {hint:?}");
            }
            kept += usize::from(right.is_some_and(|t| barycentric(locator.corners(t), x).iter().all(|&l| l > HINT_MARGIN)));
        }
        assert!(kept > 1000, "most grid points are kept by their right hint ({kept})");
    }

    #[test]
    fn triangles_near_a_box_include_every_overlapping_triangle() {
        let mesh = jittered_mesh();
        let locator = Locator::new(&mesh);
        let (lo, hi) = ([0.1, 1.0], [0.6, 1.3]);
        let mut near = Vec::new();
        locator.triangles_near(lo, hi, &mut near);
        assert!(near.windows(2).all(|w| w[0] < w[1]), "sorted, no repeats");
        for (t, c) in mesh.triangles.iter().enumerate() {
            let (a, b) = bounds(c.iter().map(|&i| mesh.nodes[i as usize]));
            let overlaps = a[0] <= hi[0] && b[0] >= lo[0] && a[1] <= hi[1] && b[1] >= lo[1];
            assert!(!overlaps || near.binary_search(&(t as u32)).is_ok(), "triangle {t}");
        }
    }
}
