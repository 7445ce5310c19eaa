//! The global linear system of a Newton step: a sparsity pattern fixed by the mesh, assembly of
//! element residuals and Jacobians into it, and sparse LU (faer) reusing its symbolic
//! factorisation for as long as the pattern lives.

use crate::element::{ElementData, Physics, D, DOFS};
use crate::mesh::Mesh;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::MatMut;

/// Unknown number of component `c` (0, 1: velocity; 2: pressure) of node `n`.
#[inline]
pub fn dof(n: usize, c: usize) -> usize {
    3 * n + c
}

#[derive(Debug, thiserror::Error)]
pub enum LinearError {
    #[error("sparse LU failed: {0}")]
    Factorisation(String),
}

/// Compressed-column pattern, values and the positions each element writes to.
pub struct System {
    pub n_dofs: usize,
    pattern: SymbolicSparseColMat<usize>,
    pub values: Vec<f64>,
    pub residual: Vec<f64>,
    /// Per element, position in `values` of local (row a, column b), row-major.
    slots: Vec<[u32; DOFS * DOFS]>,
    diagonal: Vec<u32>,
    /// ∫ N_n dΩ per node (m²).
    pub lumped_area: Vec<f64>,
    symbolic_lu: Option<SymbolicLu<usize>>,
}

impl System {
    /// The pattern of a P1–P1 mesh: every pair of nodes sharing a triangle couples all their
    /// unknowns.
    pub fn new(mesh: &Mesh) -> Self {
        let n_nodes = mesh.nodes.len();
        let mut neighbours: Vec<Vec<u32>> = (0..n_nodes as u32).map(|n| vec![n]).collect();
        for t in &mesh.triangles {
            for &a in t {
                for &b in t {
                    neighbours[a as usize].push(b);
                }
            }
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let n_dofs = 3 * n_nodes;
        let mut col_ptr = vec![0usize];
        let mut rows: Vec<usize> = Vec::new();
        for list in &neighbours {
            for _ in 0..3 {
                rows.extend(list.iter().flat_map(|&m| (0..3).map(move |d| dof(m as usize, d))));
                col_ptr.push(rows.len());
            }
        }
        let nnz = rows.len();
        let pattern = SymbolicSparseColMat::new_checked(n_dofs, n_dofs, col_ptr, None, rows);
        let position = |row: usize, col: usize| -> u32 {
            let start = pattern.col_ptr()[col];
            let column = &pattern.row_idx()[start..pattern.col_ptr()[col + 1]];
            (start + column.binary_search(&row).expect("entry in the pattern")) as u32
        };
        let slots = mesh
            .triangles
            .iter()
            .map(|t| std::array::from_fn(|ab| position(dof(t[ab / DOFS / 3] as usize, ab / DOFS % 3), dof(t[ab % DOFS / 3] as usize, ab % DOFS % 3))))
            .collect();
        let diagonal = (0..n_dofs).map(|i| position(i, i)).collect();
        let mut lumped_area = vec![0.0; n_nodes];
        for (e, t) in mesh.triangles.iter().enumerate() {
            for &n in t {
                lumped_area[n as usize] += mesh.area(e) / 3.0;
            }
        }
        Self { n_dofs, pattern, values: vec![0.0; nnz], residual: vec![0.0; n_dofs], slots, diagonal, lumped_area, symbolic_lu: None }
    }

    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// Assembles R(x) and J(x) = ∂R/∂x from the element residuals. Rows flagged in `fixed` take
    /// the Dirichlet form R_i = x_i − x̄_i, J_ii = 1, with x̄ in `fixed_value`.
    pub fn assemble(&mut self, mesh: &Mesh, data: &[ElementData], physics: &Physics, x: &[f64], fixed: &[bool], fixed_value: &[f64]) {
        self.values.fill(0.0);
        self.residual.fill(0.0);
        for (e, t) in mesh.triangles.iter().enumerate() {
            let xe: [D; DOFS] = std::array::from_fn(|a| D::variable(x[dof(t[a / 3] as usize, a % 3)], a));
            let re = crate::element::residual(&data[e], physics, &xe);
            let slots = &self.slots[e];
            for a in 0..DOFS {
                let row = dof(t[a / 3] as usize, a % 3);
                if fixed[row] {
                    continue;
                }
                self.residual[row] += re[a].value;
                for b in 0..DOFS {
                    self.values[slots[a * DOFS + b] as usize] += re[a].grad[b];
                }
            }
        }
        for (i, &is_fixed) in fixed.iter().enumerate() {
            if is_fixed {
                self.residual[i] = x[i] - fixed_value[i];
                self.values[self.diagonal[i] as usize] = 1.0;
            }
        }
    }

    /// Solves J Δx = −R in place of the residual (which then holds Δx). The symbolic LU is
    /// computed on the first call and reused afterwards. Returns the seconds spent in the
    /// (symbolic and numeric) factorisation and in the triangular solves.
    pub fn solve(&mut self) -> Result<(f64, f64), LinearError> {
        let start = std::time::Instant::now();
        if self.symbolic_lu.is_none() {
            self.symbolic_lu = Some(SymbolicLu::try_new(self.pattern.as_ref()).map_err(|e| LinearError::Factorisation(format!("{e:?}")))?);
        }
        let symbolic = self.symbolic_lu.clone().expect("just computed");
        let matrix = SparseColMatRef::new(self.pattern.as_ref(), &self.values);
        let lu = Lu::try_new_with_symbolic(symbolic, matrix).map_err(|e| LinearError::Factorisation(format!("{e:?}")))?;
        let factorised = start.elapsed().as_secs_f64();
        for r in self.residual.iter_mut() {
            *r = -*r;
        }
        let n = self.n_dofs;
        lu.solve_in_place(MatMut::from_column_major_slice_mut(&mut self.residual, n, 1));
        Ok((factorised, start.elapsed().as_secs_f64() - factorised))
    }
}
