//! Boundary conditions on named boundaries of the mesh.

use crate::mesh::Mesh;
use crate::system::dof;

/// What is imposed on one boundary.
#[derive(Clone, Debug, PartialEq)]
pub enum Condition {
    /// Prescribed superficial velocity (m/s); `[0, 0]` is no-slip.
    Velocity([f64; 2]),
    /// Inflow with a parabolic profile across the boundary, peak `max` (m/s) along the inward
    /// normal of a straight boundary: v = max · 4 s (1 − s) with s ∈ [0, 1] along it.
    Parabolic { max: f64 },
    /// Slip / symmetry: zero normal velocity, free tangential velocity (straight, axis-aligned).
    Slip,
    /// Open boundary: prescribed pressure p (Pa), i.e. traction −p n (do-nothing for the viscous
    /// part), with the backflow stabilisation of coefficient `backflow` (β ≥ 0, see
    /// [`crate::element`]) where the flow enters.
    Open { pressure: f64, backflow: f64 },
}

#[derive(Clone, Debug, PartialEq)]
pub struct BoundaryCondition {
    pub boundary: u32,
    pub condition: Condition,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BoundaryError {
    #[error("boundary `{0}`: a {1} boundary must be a straight, axis-aligned line")]
    NotAxisAligned(String, &'static str),
}

/// Dirichlet data and natural-boundary loads derived from the conditions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Constraints {
    /// Per unknown: fixed, and its value.
    pub fixed: Vec<bool>,
    pub value: Vec<f64>,
    /// Per node: ∫_Γ N_n p n ds over open boundaries (N/m), added to the momentum residual.
    pub traction: Vec<[f64; 2]>,
    /// Whether any boundary fixes the pressure level (else the mean pressure is constrained).
    pub pressure_level_fixed: bool,
    /// Boundaries with an open condition, with their backflow coefficient β.
    pub open_boundaries: Vec<(u32, f64)>,
    /// A node of the first open boundary and its prescribed pressure (Pa): the level of the
    /// hydrostatic initial state.
    pub open_reference: Option<(usize, f64)>,
}

impl Constraints {
    /// Applies the conditions in order (a node on two boundaries takes the later one's values).
    pub fn new(mesh: &Mesh, conditions: &[BoundaryCondition]) -> Result<Self, BoundaryError> {
        let n = mesh.nodes.len();
        let mut c = Self { fixed: vec![false; 3 * n], value: vec![0.0; 3 * n], traction: vec![[0.0; 2]; n], pressure_level_fixed: false, open_boundaries: Vec::new(), open_reference: None };
        for bc in conditions {
            let name = &mesh.boundaries[bc.boundary as usize];
            let nodes = mesh.boundary_nodes(bc.boundary);
            match bc.condition {
                Condition::Velocity(v) => {
                    for &m in &nodes {
                        c.fix(m as usize, 0, v[0]);
                        c.fix(m as usize, 1, v[1]);
                    }
                }
                Condition::Parabolic { max } => {
                    let (axis, inward) = straight_axis(mesh, bc.boundary).ok_or_else(|| BoundaryError::NotAxisAligned(name.clone(), "parabolic"))?;
                    let along = 1 - axis;
                    let (lo, hi) = nodes.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &m| {
                        let s = mesh.nodes[m as usize][along];
                        (lo.min(s), hi.max(s))
                    });
                    for &m in &nodes {
                        let s = (mesh.nodes[m as usize][along] - lo) / (hi - lo);
                        c.fix(m as usize, axis, inward * max * 4.0 * s * (1.0 - s));
                        c.fix(m as usize, along, 0.0);
                    }
                }
                Condition::Slip => {
                    let (axis, _) = straight_axis(mesh, bc.boundary).ok_or_else(|| BoundaryError::NotAxisAligned(name.clone(), "slip"))?;
                    for &m in &nodes {
                        c.fix(m as usize, axis, 0.0);
                    }
                }
                Condition::Open { pressure, backflow } => {
                    c.pressure_level_fixed = true;
                    c.open_boundaries.push((bc.boundary, backflow));
                    if let (None, Some(&m)) = (c.open_reference, nodes.first()) {
                        c.open_reference = Some((m as usize, pressure));
                    }
                    for e in mesh.boundary_edges.iter().filter(|e| e.boundary == bc.boundary) {
                        let [a, b] = e.nodes.map(|i| mesh.nodes[i as usize]);
                        // Outward normal of an edge oriented with the domain on its left: (dy, −dx)/L;
                        // ∫ N_n ds = L/2 on each end, so each node gets p (dy, −dx)/2.
                        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                        for &m in &e.nodes {
                            let t = &mut c.traction[m as usize];
                            t[0] += 0.5 * pressure * dy;
                            t[1] -= 0.5 * pressure * dx;
                        }
                    }
                }
            }
        }
        Ok(c)
    }

    fn fix(&mut self, node: usize, component: usize, value: f64) {
        self.fixed[dof(node, component)] = true;
        self.value[dof(node, component)] = value;
    }
}

/// For a straight boundary normal to the x (axis 0) or y (axis 1) direction: the axis of its
/// normal and the sign of the inward normal along it.
fn straight_axis(mesh: &Mesh, boundary: u32) -> Option<(usize, f64)> {
    let mut axis = None;
    for e in mesh.boundary_edges.iter().filter(|e| e.boundary == boundary) {
        let [a, b] = e.nodes.map(|i| mesh.nodes[i as usize]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        // Inward normal (−dy, dx)/L for an edge with the domain on its left.
        let this = if dx.abs() <= 1e-9 * len { (0, -dy.signum()) } else if dy.abs() <= 1e-9 * len { (1, dx.signum()) } else { return None };
        if axis.is_some_and(|a: (usize, f64)| a.0 != this.0) {
            return None;
        }
        axis = Some((this.0, this.1));
    }
    axis
}
