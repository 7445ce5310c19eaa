//! Porosity of the fluid mesh from the disks (docs/design.md §4.1): each disk's volume V_p is spread
//! over the nodes with weights w_pi summing to one (the *kernel*), and
//!   φ_i = 1 − Σ_p w_pi V_p / ∫N_i dΩ,
//! so that Σ_i (1 − φ_i) ∫N_i dΩ = Σ_p V_p Σ_i w_pi = Σ_p V_p exactly (before clamping). The same
//! weights spread the drag's reaction on the fluid and average the fluid velocity the drag sees
//! ([`crate::coupling::forces`]), which makes the drag's momentum balance exact.

use super::locator::{Locator, Location};
use super::overlap::disk_triangle_area;
use crate::mesh::Mesh;
use schemas::protocol::DiskState;
use serde::{Deserialize, Serialize};

/// How a disk's volume is spread over the nodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PorosityMethod {
    /// Lumped P1 projection of a point volume at the centre: w_pi = N_i(x_p).
    #[default]
    Lumped,
    /// Exact overlap: w_pi = Σ_{e ∋ i} (A_pe / 3) / Σ_e A_pe with A_pe the area of the disk inside
    /// triangle e (circle–triangle clipping), i.e. the solid area V_p A_pe / Σ_e A_pe placed in
    /// triangle e and lumped to its nodes in thirds. Σ_e A_pe = π r² for a disk inside the mesh,
    /// so this is the disk's area scaled by V_p / (π r²) (the scene's volume scale); the part of
    /// a disk outside the mesh (a disk pressed into a wall) is spread over the part inside.
    Exact,
}

/// Per disk, the nodes and weights its volume and its reaction go to (Σ weights = 1).
#[derive(Clone, Debug, Default)]
pub struct Kernel {
    start: Vec<usize>,
    entries: Vec<(u32, f64)>,
    near: Vec<u32>,
}

impl Kernel {
    /// The kernel of `disks`, located at `locations` (their centres), by `method`.
    pub fn build(&mut self, mesh: &Mesh, locator: &Locator, method: PorosityMethod, disks: &[DiskState], locations: &[Location]) {
        self.start.clear();
        self.entries.clear();
        self.start.push(0);
        for (disk, location) in disks.iter().zip(locations) {
            let first = self.entries.len();
            if method == PorosityMethod::Exact {
                self.push_overlaps(mesh, locator, disk);
            }
            if self.entries.len() == first {
                // Lumped, or a disk so small that its clipped area underflowed.
                let nodes = mesh.triangles[location.triangle];
                self.entries.extend((0..3).map(|k| (nodes[k], location.barycentric[k])));
            }
            self.start.push(self.entries.len());
        }
    }

    /// Weights (node, w_pi) of disk `p`.
    pub fn weights(&self, p: usize) -> &[(u32, f64)] {
        &self.entries[self.start[p]..self.start[p + 1]]
    }

    /// Exact overlap weights: A_pe / (3 Σ_e A_pe) to each node of each triangle the disk overlaps.
    fn push_overlaps(&mut self, mesh: &Mesh, locator: &Locator, disk: &DiskState) {
        let (c, r) = (disk.position, disk.radius);
        self.near.clear();
        locator.triangles_near([c[0] - r, c[1] - r], [c[0] + r, c[1] + r], &mut self.near);
        let first = self.entries.len();
        let mut total = 0.0;
        for &t in &self.near {
            let area = disk_triangle_area(c, r, locator.corners(t as usize));
            if area > 0.0 {
                total += area;
                self.entries.extend(mesh.triangles[t as usize].map(|n| (n, area / 3.0)));
            }
        }
        for entry in &mut self.entries[first..] {
            entry.1 /= total;
        }
    }
}

/// What a porosity update placed on the mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PorosityReport {
    /// Σ_p V_p (m²).
    pub disk_volume: f64,
    /// Σ_i (1 − φ_i) ∫N_i before the clamp (equal to `disk_volume` to round-off), and after it
    /// (what the fluid sees).
    pub solid_volume: f64,
    pub clamped_solid_volume: f64,
    /// Smallest nodal porosity before the clamp (may be below φ_min, or negative).
    pub min_porosity: f64,
    /// Nodes raised to φ_min.
    pub clamped_nodes: usize,
}

impl PorosityReport {
    /// Solid volume the clamp removed (m²).
    pub fn removed_by_clamp(&self) -> f64 {
        self.solid_volume - self.clamped_solid_volume
    }
}

/// Nodal porosity φ_i = max(φ_min, 1 − Σ_p w_pi V_p / ∫N_i dΩ) into `phi`, with `nodal_area`
/// the lumped areas ∫N_i dΩ (docs/design.md §4.1).
pub fn nodal_porosity(kernel: &Kernel, disks: &[DiskState], nodal_area: &[f64], min_porosity: f64, phi: &mut [f64]) -> PorosityReport {
    phi.fill(0.0);
    for (p, disk) in disks.iter().enumerate() {
        for &(node, w) in kernel.weights(p) {
            phi[node as usize] += w * disk.volume;
        }
    }
    let mut report = PorosityReport { disk_volume: disks.iter().map(|d| d.volume).sum(), solid_volume: 0.0, clamped_solid_volume: 0.0, min_porosity: f64::INFINITY, clamped_nodes: 0 };
    for (phi, &area) in phi.iter_mut().zip(nodal_area) {
        *phi = 1.0 - *phi / area;
        report.solid_volume += (1.0 - *phi) * area;
        report.min_porosity = report.min_porosity.min(*phi);
        // A weight of −1e-12 (a disk on an element edge, located with a tolerance) can leave a
        // node at 1 + ε: a round-off, not fluid.
        *phi = phi.min(1.0);
        if *phi < min_porosity {
            *phi = min_porosity;
            report.clamped_nodes += 1;
        }
        report.clamped_solid_volume += (1.0 - *phi) * area;
    }
    report
}

/// Whether the mesh is coarser than the grains, as the unresolved method assumes (docs/design.md §3.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SizeCheck {
    /// h_min ≥ d_max.
    Coarser { smallest_element: f64, largest_disk: f64 },
    /// h_min < d_max: some element is smaller than the largest disk.
    Finer { smallest_element: f64, largest_disk: f64 },
}

/// Compares the smallest element size h = 2 √(A/π) (the equivalent-disc diameter of
/// [`crate::element`]) with the largest disk diameter 2 r.
///
/// The adapter *warns* on [`SizeCheck::Finer`] and runs on: porosity and forces stay exactly
/// conservative on any mesh, but on elements smaller than a grain the nodal porosity becomes
/// noisy and may hit the clamp (whose removed volume each [`PorosityReport`] states), and the
/// averaged equations lose their meaning there. A locally refined mesh that the grains never
/// reach is legitimate, which is why this is not a refusal.
pub fn check_sizes(mesh: &Mesh, disks: &[DiskState]) -> SizeCheck {
    let smallest_element = (0..mesh.triangles.len()).map(|e| 2.0 * (mesh.area(e) / std::f64::consts::PI).sqrt()).fold(f64::INFINITY, f64::min);
    let largest_disk = disks.iter().map(|d| 2.0 * d.radius).fold(0.0, f64::max);
    if smallest_element >= largest_disk {
        SizeCheck::Coarser { smallest_element, largest_disk }
    } else {
        SizeCheck::Finer { smallest_element, largest_disk }
    }
}
