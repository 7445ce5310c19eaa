//! Structured triangle mesh of a rectangle.

use super::{BoundaryEdge, Mesh};

/// The rectangle [x0, x0 + width] × [y0, y0 + height] split into nx × ny cells, each cut into two
/// triangles along alternating diagonals (a criss-cross-free pattern without a preferred
/// direction). Boundaries: 0 = Left, 1 = Right, 2 = Bottom, 3 = Top.
pub fn rectangle(origin: [f64; 2], width: f64, height: f64, nx: usize, ny: usize) -> Mesh {
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let nodes = (0..=ny)
        .flat_map(|j| (0..=nx).map(move |i| [origin[0] + width * i as f64 / nx as f64, origin[1] + height * j as f64 / ny as f64]))
        .collect();
    let mut triangles = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            } else {
                triangles.push([a, b, d]);
                triangles.push([b, c, d]);
            }
        }
    }
    let mut boundary_edges = Vec::new();
    for j in 0..ny {
        boundary_edges.push(BoundaryEdge { nodes: [id(0, j + 1), id(0, j)], boundary: 0 });
        boundary_edges.push(BoundaryEdge { nodes: [id(nx, j), id(nx, j + 1)], boundary: 1 });
    }
    for i in 0..nx {
        boundary_edges.push(BoundaryEdge { nodes: [id(i, 0), id(i + 1, 0)], boundary: 2 });
        boundary_edges.push(BoundaryEdge { nodes: [id(i + 1, ny), id(i, ny)], boundary: 3 });
    }
    Mesh { nodes, triangles, boundary_edges, boundaries: ["Left", "Right", "Bottom", "Top"].map(String::from).to_vec() }
}
