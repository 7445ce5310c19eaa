//! Triangle meshes of the fluid domain: nodes, counter-clockwise linear triangles, and named
//! boundary edges. Built by the structured rectangle mesher or read from gmsh `.msh` 4.1 files.

mod gmsh;
mod rectangle;

pub use gmsh::{read_msh, MeshError};
pub use rectangle::rectangle;

/// A 2D mesh of linear (P1) triangles.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// Node coordinates (m).
    pub nodes: Vec<[f64; 2]>,
    /// Triangles as node indices, counter-clockwise (positive area).
    pub triangles: Vec<[u32; 3]>,
    /// Boundary edges, each with the index of its boundary in `boundaries`.
    pub boundary_edges: Vec<BoundaryEdge>,
    /// Boundary names (gmsh physical names, or Left/Right/Bottom/Top for rectangles).
    pub boundaries: Vec<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoundaryEdge {
    pub nodes: [u32; 2],
    pub boundary: u32,
}

impl Mesh {
    /// Signed area of triangle `t` (m²): ½ (x₁ − x₀) × (x₂ − x₀).
    pub fn area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangles[t].map(|i| self.nodes[i as usize]);
        0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    }

    /// Index of the boundary called `name`.
    pub fn boundary(&self, name: &str) -> Option<u32> {
        self.boundaries.iter().position(|b| b == name).map(|i| i as u32)
    }

    /// Nodes lying on boundary `boundary`, sorted and without repeats.
    pub fn boundary_nodes(&self, boundary: u32) -> Vec<u32> {
        let mut nodes: Vec<u32> = self.boundary_edges.iter().filter(|e| e.boundary == boundary).flat_map(|e| e.nodes).collect();
        nodes.sort_unstable();
        nodes.dedup();
        nodes
    }
}

impl Mesh {
    /// Orients every boundary edge with the domain on its left (so that (dy, −dx)/L is the
    /// outward normal), using the triangle that owns the edge. Returns the index of an edge that
    /// belongs to no triangle, if any.
    pub fn orient_boundary_edges(&mut self) -> Result<(), usize> {
        let mut owner = std::collections::HashMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                // In a counter-clockwise triangle the interior is left of a → b.
                owner.insert((a.min(b), a.max(b)), (a, b));
            }
        }
        for (i, e) in self.boundary_edges.iter_mut().enumerate() {
            let [a, b] = e.nodes;
            let &(p, q) = owner.get(&(a.min(b), a.max(b))).ok_or(i)?;
            e.nodes = [p, q];
        }
        Ok(())
    }
}

impl Mesh {
    /// The triangle containing `x` and the barycentric coordinates of `x` in it (linear search;
    /// points on a shared edge go to the first triangle found).
    pub fn locate(&self, x: [f64; 2]) -> Option<(usize, [f64; 3])> {
        self.triangles.iter().enumerate().find_map(|(t, tri)| {
            let [a, b, c] = tri.map(|i| self.nodes[i as usize]);
            let det = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            let l1 = ((x[0] - a[0]) * (c[1] - a[1]) - (x[1] - a[1]) * (c[0] - a[0])) / det;
            let l2 = ((b[0] - a[0]) * (x[1] - a[1]) - (b[1] - a[1]) * (x[0] - a[0])) / det;
            let l0 = 1.0 - l1 - l2;
            let eps = -1e-12;
            (l0 >= eps && l1 >= eps && l2 >= eps).then_some((t, [l0, l1, l2]))
        })
    }
}
