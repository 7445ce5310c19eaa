//! The global linear system of a Newton step, J(x) Δx = −R(x): a compressed-column pattern
//! fixed by the mesh, the finite-element assembly of the element residuals and Jacobians into
//! it (R = Σₑ Aₑᵀ Rₑ, J = Σₑ Aₑᵀ (∂Rₑ/∂xₑ) Aₑ, Aₑ the element's gather), and its solve with
//! the multifrontal block LU of [`crate::block_lu`], faer's sparse LU standing in where the
//! block LU is not accurate enough. Both symbolic analyses are kept for as long as the
//! pattern lives, since the mesh, hence the pattern, does not change between Newton steps
//! (docs/design.md §3.3–3.4).

use crate::block_lu::BlockLu;
use crate::element::{Element, Physics, D, DOFS};
use crate::mesh::Mesh;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::MatMut;
use rayon::prelude::*;

/// Unknown number of component `c` (0, 1: velocity; 2: pressure) of node `n`.
#[inline]
pub fn dof(n: usize, c: usize) -> usize {
    3 * n + c
}

/// A sparse factorisation that failed: faer's symbolic or numeric LU, or the block LU's
/// analysis of the pattern.
#[derive(Debug, thiserror::Error)]
pub enum LinearError {
    #[error("sparse LU failed: {0}")]
    Factorisation(String),
}

/// Smallest share of the assembly worth a part: each part evaluates again the elements on
/// its borders (one row of elements per border on a structured mesh) and is handed over to
/// rayon's pool; on fewer elements these costs exceed what the second thread saves.
const ELEMENTS_PER_PART: usize = 2000;

/// The same for the residual alone: without derivatives or the scatter into the matrix an
/// element costs an order of magnitude less than with its Jacobian, so a part must hold more
/// elements to pay for its hand-over, all the more in a coupled run, where a worker may wait
/// for a core that the other processes hold.
const ELEMENTS_PER_RESIDUAL_PART: usize = 5000;

/// The nodes `nodes` (a range of node numbers) and, in increasing order, every element with a
/// node among them: one thread's share of the assembly.
struct Part {
    nodes: std::ops::Range<usize>,
    elements: Vec<u32>,
}

/// The factorisation of the last factorised Jacobian: the block LU's numeric factors, or faer's
/// LU when the block LU was not accurate enough for it.
enum Factors {
    Block,
    Faer(Lu<usize, f64>),
}

/// The Newton system on a fixed pattern: J in compressed columns (`values` in the order of the
/// pattern), R, the slot in `values` of each element's local entries, and the factorisations
/// kept from one solve to the next.
pub struct System {
    pub n_dofs: usize,
    pub(crate) pattern: SymbolicSparseColMat<usize>,
    pub values: Vec<f64>,
    pub residual: Vec<f64>,
    /// Per element, position in `values` of local (row a, column b), row-major.
    slots: Vec<[u32; DOFS * DOFS]>,
    diagonal: Vec<u32>,
    /// The assembly's parts: consecutive node ranges with about as many elements each, at least
    /// [`ELEMENTS_PER_PART`] elements, four per thread of rayon's pool (one if it has one
    /// thread), so that when another process holds a core, work stealing hands the parts of
    /// the thread waiting for it to the others.
    parts: Vec<Part>,
    /// The parts of the residual alone: one per thread, of at least
    /// [`ELEMENTS_PER_RESIDUAL_PART`] elements.
    residual_parts: Vec<Part>,
    /// ∫ N_n dΩ per node (m²).
    pub lumped_area: Vec<f64>,
    /// Built on the first solve and kept while the pattern lives: the block LU, and faer's
    /// symbolic LU for the Jacobians the block LU cannot factorise accurately.
    block_lu: Option<Result<BlockLu, LinearError>>,
    symbolic_lu: Option<SymbolicLu<usize>>,
    /// Which factors hold the last factorised Jacobian (`None` before the first solve).
    factors: Option<Factors>,
    /// −R (the right-hand side) and scratch of the solve.
    pub(crate) rhs: Vec<f64>,
    pub(crate) work: Vec<f64>,
}

impl System {
    /// The pattern of a P1–P1 mesh: every pair of nodes sharing a triangle couples all their
    /// unknowns (a dense 3 × 3 block), so the pattern is structurally symmetric; rows are
    /// sorted in each column, where a binary search finds each element entry's slot once.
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
        let threads = rayon::current_num_threads();
        let parts = partition(mesh, if threads > 1 { (4 * threads).min(mesh.triangles.len() / ELEMENTS_PER_PART).max(1) } else { 1 });
        let residual_parts = partition(mesh, threads.min(mesh.triangles.len() / ELEMENTS_PER_RESIDUAL_PART).max(1));
        let mut lumped_area = vec![0.0; n_nodes];
        for (e, t) in mesh.triangles.iter().enumerate() {
            for &n in t {
                lumped_area[n as usize] += mesh.area(e) / 3.0;
            }
        }
        Self { n_dofs, pattern, values: vec![0.0; nnz], residual: vec![0.0; n_dofs], slots, diagonal, parts, residual_parts, lumped_area, block_lu: None, symbolic_lu: None, factors: None, rhs: vec![0.0; n_dofs], work: vec![0.0; n_dofs] }
    }

    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// Assembles R(x) and J(x) = ∂R/∂x from the element residuals. Rows flagged in `fixed` take
    /// the Dirichlet form R_i = x_i − x̄_i, J_ii = 1, with x̄ in `fixed_value`.
    ///
    /// In parallel over the [`Part`]s: a part owns the residual rows and the
    /// Jacobian columns of its nodes and evaluates every element touching them (the few elements
    /// on the border between parts are evaluated by both), so each entry receives its element
    /// contributions in increasing element order, as in a serial loop: the result is the same,
    /// bit for bit, whatever the number of parts.
    pub fn assemble(&mut self, mesh: &Mesh, data: &[Element], physics: &Physics, x: &[f64], fixed: &[bool], fixed_value: &[f64]) {
        let col_ptr = self.pattern.col_ptr();
        let (mut values, mut residual) = (&mut self.values[..], &mut self.residual[..]);
        let mut jobs = Vec::with_capacity(self.parts.len());
        for part in &self.parts {
            let (v, rest) = values.split_at_mut(col_ptr[dof(part.nodes.end, 0)] - col_ptr[dof(part.nodes.start, 0)]);
            let (r, rest_r) = residual.split_at_mut(dof(part.nodes.end, 0) - dof(part.nodes.start, 0));
            (values, residual) = (rest, rest_r);
            jobs.push((part, v, r));
        }
        let slots = &self.slots;
        let job = |(part, values, residual): (&Part, &mut [f64], &mut [f64])| {
            let (first_value, first_row) = (col_ptr[dof(part.nodes.start, 0)], dof(part.nodes.start, 0));
            values.fill(0.0);
            residual.fill(0.0);
            for &e in &part.elements {
                let (e, t) = (e as usize, mesh.triangles[e as usize]);
                let xe: [D; DOFS] = std::array::from_fn(|a| D::variable(x[dof(t[a / 3] as usize, a % 3)], a));
                let re = crate::element::residual(&data[e], physics, &xe);
                let owned = t.map(|n| part.nodes.contains(&(n as usize)));
                for a in 0..DOFS {
                    let row = dof(t[a / 3] as usize, a % 3);
                    if fixed[row] {
                        continue;
                    }
                    if owned[a / 3] {
                        residual[row - first_row] += re[a].value;
                    }
                    for b in (0..DOFS).filter(|b| owned[b / 3]) {
                        values[slots[e][a * DOFS + b] as usize - first_value] += re[a].grad[b];
                    }
                }
            }
        };
        jobs.into_par_iter().with_max_len(1).for_each(job);
        for (i, &is_fixed) in fixed.iter().enumerate() {
            if is_fixed {
                self.residual[i] = x[i] - fixed_value[i];
                self.values[self.diagonal[i] as usize] = 1.0;
            }
        }
    }

    /// Assembles R(x) alone, from the element residuals on `f64`: bit for bit the residual
    /// [`System::assemble`] gives at the same state (each row sums its elements in increasing
    /// order either way). In parallel over [`System::residual_parts`], like the Jacobian's
    /// assembly. The Jacobian in `values`, and its factors, stay as they were.
    pub fn assemble_residual(&mut self, mesh: &Mesh, data: &[Element], physics: &Physics, x: &[f64], fixed: &[bool], fixed_value: &[f64]) {
        let mut residual = &mut self.residual[..];
        let mut jobs = Vec::with_capacity(self.residual_parts.len());
        for part in &self.residual_parts {
            let (r, rest) = residual.split_at_mut(dof(part.nodes.end, 0) - dof(part.nodes.start, 0));
            residual = rest;
            jobs.push((part, r));
        }
        let job = |(part, residual): (&Part, &mut [f64])| {
            let first_row = dof(part.nodes.start, 0);
            residual.fill(0.0);
            for &e in &part.elements {
                let t = mesh.triangles[e as usize];
                let xe: [f64; DOFS] = std::array::from_fn(|a| x[dof(t[a / 3] as usize, a % 3)]);
                let re = crate::element::residual(&data[e as usize], physics, &xe);
                for (a, r) in re.into_iter().enumerate() {
                    let row = dof(t[a / 3] as usize, a % 3);
                    if part.nodes.contains(&(t[a / 3] as usize)) && !fixed[row] {
                        residual[row - first_row] += r;
                    }
                }
            }
        };
        jobs.into_par_iter().with_max_len(1).for_each(job);
        for (i, &is_fixed) in fixed.iter().enumerate() {
            if is_fixed {
                self.residual[i] = x[i] - fixed_value[i];
            }
        }
    }

    /// Factorises the Jacobian in `values` and solves J Δx = −R in place of the residual (which
    /// then holds Δx), with the block LU ([`BlockLu`]); if its residual ‖J Δx + R‖ exceeds
    /// 10⁻⁸ ‖R‖ (its pivoting, restricted to each supernode's rows, was not enough), again with
    /// faer's sparse LU, which pivots over all rows. The symbolic factorisations are computed on
    /// first use and reused afterwards; the factors are kept for [`System::solve_again`].
    /// Returns the seconds spent in the (symbolic and numeric) factorisation and in the
    /// triangular solves.
    pub fn solve(&mut self) -> Result<(f64, f64), LinearError> {
        let start = std::time::Instant::now();
        self.set_rhs();
        let block = self.block_lu.get_or_insert_with(|| BlockLu::new(&self.pattern));
        if let Ok(lu) = block {
            lu.factorise(&self.values);
            let factorised = start.elapsed().as_secs_f64();
            self.residual.copy_from_slice(&self.rhs);
            lu.solve(&mut self.residual, &mut self.work);
            if self.accurate() {
                self.factors = Some(Factors::Block);
                return Ok((factorised, start.elapsed().as_secs_f64() - factorised));
            }
        }
        let error = |e: &dyn std::fmt::Debug| LinearError::Factorisation(format!("{e:?}"));
        if self.symbolic_lu.is_none() {
            self.symbolic_lu = Some(SymbolicLu::try_new(self.pattern.as_ref()).map_err(|e| error(&e))?);
        }
        let symbolic = self.symbolic_lu.clone().expect("just computed");
        let lu = Lu::try_new_with_symbolic(symbolic, SparseColMatRef::new(self.pattern.as_ref(), &self.values)).map_err(|e| error(&e))?;
        let factorised = start.elapsed().as_secs_f64();
        self.residual.copy_from_slice(&self.rhs);
        lu.solve_in_place(MatMut::from_column_major_slice_mut(&mut self.residual, self.n_dofs, 1));
        self.factors = Some(Factors::Faer(lu));
        Ok((factorised, start.elapsed().as_secs_f64() - factorised))
    }

    /// Solves J₀ Δx = −R in place of the residual with the factors of the last Jacobian J₀ that
    /// [`System::solve`] factorised (the modified Newton step); returns the seconds it took.
    pub fn solve_again(&mut self) -> f64 {
        let start = std::time::Instant::now();
        self.set_rhs();
        self.residual.copy_from_slice(&self.rhs);
        match &self.factors {
            Some(Factors::Block) => self.block_lu.as_ref().and_then(|b| b.as_ref().ok()).expect("the block LU factorised the last Jacobian").solve(&mut self.residual, &mut self.work),
            Some(Factors::Faer(lu)) => lu.solve_in_place(MatMut::from_column_major_slice_mut(&mut self.residual, self.n_dofs, 1)),
            None => panic!("solve_again() before any solve()"),
        }
        start.elapsed().as_secs_f64()
    }

    fn set_rhs(&mut self) {
        for (b, r) in self.rhs.iter_mut().zip(&self.residual) {
            *b = -r;
        }
    }

    /// Whether x (in `residual`) solves J x = b (in `rhs`) to ‖J x − b‖ ≤ 10⁻⁸ ‖b‖: the check
    /// that decides whether the block LU's solve stands.
    pub(crate) fn accurate(&mut self) -> bool {
        let r = &mut self.work;
        r.iter_mut().zip(&self.rhs).for_each(|(r, b)| *r = -b);
        for (j, &xj) in self.residual.iter().enumerate() {
            let range = self.pattern.col_ptr()[j]..self.pattern.col_ptr()[j + 1];
            for (&i, &a) in self.pattern.row_idx()[range.clone()].iter().zip(&self.values[range]) {
                r[i] += a * xj;
            }
        }
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        norm(r) <= 1e-8 * norm(&self.rhs)
    }
}

/// `count` consecutive node ranges, cut where the running count of (element, node) incidences
/// reaches k/count of the total, each with the elements touching it.
fn partition(mesh: &Mesh, count: usize) -> Vec<Part> {
    let n = mesh.nodes.len();
    let mut incidences = vec![0usize; n + 1];
    for t in &mesh.triangles {
        for &v in t {
            incidences[v as usize + 1] += 1;
        }
    }
    for v in 0..n {
        incidences[v + 1] += incidences[v];
    }
    let mut cuts: Vec<usize> = (0..count).map(|k| incidences.partition_point(|&c| c * count < k * incidences[n])).collect();
    cuts.push(n);
    let mut parts: Vec<Part> = cuts.windows(2).map(|c| Part { nodes: c[0]..c[1], elements: Vec::new() }).collect();
    for (e, t) in mesh.triangles.iter().enumerate() {
        let mut touched: Vec<usize> = t.iter().map(|&v| cuts.partition_point(|&c| c <= v as usize) - 1).collect();
        touched.sort_unstable();
        touched.dedup();
        for k in touched {
            parts[k].elements.push(e as u32);
        }
    }
    parts
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::element::{ElementData, Properties};
    use crate::mesh::rectangle;

    /// A Jacobian like the bench's cavity (1 × 1, Re = 100, walls fixed, one pressure pinned), or
    /// like a coupled run's tank (0.4 × 0.15 water, slip walls, open top, a porous column with
    /// friction in the corner).
    pub(crate) fn jacobian(n: usize, coupled: bool) -> System {
        jacobian_in_parts(n, coupled, None, System::assemble)
    }

    type Assembly = fn(&mut System, &Mesh, &[Element], &Physics, &[f64], &[bool], &[f64]);

    /// [`jacobian`] assembled by `assemble` in `parts` parts (default: those of [`System::new`]).
    fn jacobian_in_parts(n: usize, coupled: bool, parts: Option<usize>, assemble: Assembly) -> System {
        let mesh = if coupled { rectangle([0.0, 0.0], 0.4, 0.15, n, 3 * n / 8) } else { rectangle([0.0, 0.0], 1.0, 1.0, n, n) };
        let physics = Properties { rho: if coupled { 1000.0 } else { 1.0 }, eta: 0.01, gravity: [0.0, -9.81], advection: true, solid_pressure: coupled }.at_step(0.01);
        let column = |q: [f64; 2]| coupled && q[0] < 0.1 && q[1] < 0.1;
        let data: Vec<Element> = (0..mesh.triangles.len())
            .map(|e| {
                let p = mesh.triangles[e].map(|i| mesh.nodes[i as usize]);
                let area = mesh.area(e);
                let grad = std::array::from_fn(|i| {
                    let (j, k) = ((i + 1) % 3, (i + 2) % 3);
                    [(p[j][1] - p[k][1]) / (2.0 * area), (p[k][0] - p[j][0]) / (2.0 * area)]
                });
                let phi = p.map(|q| if column(q) { 0.4 } else { 1.0 });
                let friction = p.map(|q| if column(q) { 2e5 } else { 0.0 });
                Element::new(&ElementData { grad, area, phi, phi_old: phi, v_old: p.map(|q| [q[1], -q[0]]), force: [[0.0; 2]; 3], friction, open_edges: [[0.0; 2]; 3], backflow: [0.0; 3] }, &physics)
            })
            .collect();
        let mut system = System::new(&mesh);
        let x: Vec<f64> = mesh.nodes.iter().flat_map(|q| [(3.0 * q[0]).sin() * q[1], -q[0] * q[1], 9810.0 * (0.15 - q[1])]).collect();
        let mut fixed = vec![false; system.n_dofs];
        for e in &mesh.boundary_edges {
            for &node in &e.nodes {
                for c in 0..2 {
                    fixed[dof(node as usize, c)] |= !coupled || [e.boundary < 2, e.boundary == 2][c];
                }
            }
        }
        fixed[2] |= !coupled;
        if let Some(count) = parts {
            system.parts = partition(&mesh, count);
            system.residual_parts = partition(&mesh, count);
            assert_eq!(system.parts.iter().map(|p| p.nodes.len()).sum::<usize>(), mesh.nodes.len());
        }
        assemble(&mut system, &mesh, &data, &physics, &x, &fixed, &x.clone());
        system
    }

    /// The residual alone (element residuals on f64), in any number of parts, is the residual of
    /// the Jacobian's assembly (on dual numbers), bit for bit, on the cavity and on the tank with
    /// its porous column.
    #[test]
    fn residual_alone_is_the_residual_of_the_jacobian_assembly() {
        for coupled in [false, true] {
            let full = jacobian_in_parts(13, coupled, Some(3), System::assemble);
            assert!(full.residual.iter().any(|&r| r != 0.0));
            for parts in [1, 2, 5] {
                let alone = jacobian_in_parts(13, coupled, Some(parts), System::assemble_residual);
                assert!(full.residual.iter().zip(&alone.residual).all(|(a, b)| a.to_bits() == b.to_bits()), "coupled: {coupled}, {parts} parts");
            }
        }
    }

    /// The assembly in 1, 2, 3 or 7 parts gives the same residual and Jacobian, bit for bit.
    #[test]
    fn assembly_is_the_same_in_any_number_of_parts() {
        let serial = jacobian_in_parts(13, true, Some(1), System::assemble);
        for count in [2, 3, 7] {
            let system = jacobian_in_parts(13, true, Some(count), System::assemble);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert!(bits(&system.values) == bits(&serial.values) && bits(&system.residual) == bits(&serial.residual), "{count} parts");
        }
    }
}
