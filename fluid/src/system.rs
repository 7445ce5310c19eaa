//! The global linear system of a Newton step: a sparsity pattern fixed by the mesh, assembly of
//! element residuals and Jacobians into it, and a multifrontal block LU ([`BlockLu`], on faer's
//! AMD ordering, symbolic Cholesky structure and dense kernels) reusing its symbolic
//! factorisation for as long as the pattern lives.

use crate::element::{Element, Physics, D, DOFS};
use crate::mesh::Mesh;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::factor::{lu_in_place, lu_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_unit_lower_triangular_in_place};
use faer::prelude::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholeskyRaw, SymmetricOrdering};
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Accum, MatMut, Par, Side};
use rayon::prelude::*;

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

/// Smallest share of the assembly worth a part: below it, the elements evaluated twice on the
/// borders between parts (one row of elements per border on a structured mesh, 22 % of a 1k-node
/// cavity's elements in 8 parts) and the hand-over to the pool cost more than they save.
const ELEMENTS_PER_PART: usize = 2000;

/// The same for the residual alone, about ten times cheaper per element than with the Jacobian
/// (no derivatives, no scatter into the matrix), so that its parts are only worth it larger.
/// Measured: on the coupled bench's 1,872 elements two parts of 936 saved nothing in one process
/// and cost 1–2 ms per coupled step in three processes (a worker waiting for a core the other
/// processes hold); on 200k elements two parts halve the residual's time.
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

/// Compressed-column pattern, values and the positions each element writes to.
pub struct System {
    pub n_dofs: usize,
    pattern: SymbolicSparseColMat<usize>,
    pub values: Vec<f64>,
    pub residual: Vec<f64>,
    /// Per element, position in `values` of local (row a, column b), row-major.
    slots: Vec<[u32; DOFS * DOFS]>,
    diagonal: Vec<u32>,
    /// The assembly's parts, four per thread of rayon's pool (one if it has one thread), of at
    /// least [`ELEMENTS_PER_PART`] elements: consecutive node ranges with about as many
    /// elements each.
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
    rhs: Vec<f64>,
    work: Vec<f64>,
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
    /// then holds Δx), with the block LU ([`BlockLu`]), or with faer's sparse LU (partial
    /// pivoting over all rows) if the block LU's residual ‖J Δx + R‖ exceeds 10⁻⁸ ‖R‖. The
    /// symbolic factorisations are computed on first use and reused afterwards; the factors are
    /// kept for [`System::solve_again`]. Returns the seconds spent in the (symbolic and numeric)
    /// factorisation and in the triangular solves.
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

    /// Whether x (in `residual`) solves J x = b (in `rhs`) to ‖J x − b‖ ≤ 10⁻⁸ ‖b‖.
    fn accurate(&mut self) -> bool {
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

/// Σ aᵢ bᵢ in eight interleaved partial sums (vectorised; the same order every time).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut sums = [0.0; 8];
    for (a, b) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            sums[k] += a[k] * b[k];
        }
    }
    let tail = a.len() - a.len() % 8;
    sums.iter().sum::<f64>() + a[tail..].iter().zip(&b[tail..]).map(|(a, b)| a * b).sum::<f64>()
}

/// Multifrontal sparse LU of a structurally symmetric matrix, P A Pᵀ = L U, on the supernodes of
/// the Cholesky structure of A.
///
/// Ordering: AMD on the pattern of A (faer's). The three unknowns of a node have identical
/// columns, so AMD keeps them together and every supernode holds whole nodes: its diagonal block
/// contains each node's full (v_x, v_y, p) block, and row pivoting inside that block (partial
/// pivoting restricted to the supernode's rows) handles the small PSPG pressure diagonal without
/// changing the structure. The fill is that of a Cholesky factor of A, twice. faer's sparse LU
/// pivots over all rows, so it sizes L and U by the Cholesky factor of AᵀA (COLAMD order): 4–5
/// times these entries here (18.7 M against 3.9 M at 10k nodes), and on small systems (the
/// default scene's 656 nodes) it picks its slow simplicial variant. A solve whose residual shows that the restricted pivoting
/// was not enough is redone by the caller with faer's LU.
struct BlockLu {
    /// New index → old index of the symmetric permutation P.
    perm: Vec<usize>,
    /// Supernode s: columns `begin[s]..begin[s + 1]` (permuted), front rows
    /// `rows[ptr[s]..ptr[s + 1]]`: its own columns, then the rows below them in L.
    begin: Vec<usize>,
    ptr: Vec<usize>,
    rows: Vec<usize>,
    /// Children of s: `children[child_ptr[s]..child_ptr[s + 1]]`; `relative[ptr[c] + w_c + i]`:
    /// position in the parent's front of the i-th row below child c.
    child_ptr: Vec<usize>,
    children: Vec<usize>,
    relative: Vec<usize>,
    /// The same map as runs of consecutive rows, `runs[run_ptr[c]..run_ptr[c + 1]]` for child c
    /// (the extend-add adds whole runs, which vectorises).
    runs: Vec<Run>,
    run_ptr: Vec<usize>,
    /// Per supernode, (index in A's values, position in its column-major front).
    entry_ptr: Vec<usize>,
    entries: Vec<(usize, usize)>,
    /// Per supernode at `value_ptr[s]`: its m × w columns (L₁₁\\U₁₁ over L₂₁), then U₁₂ by rows.
    value_ptr: Vec<usize>,
    values: Vec<f64>,
    /// Row order inside each supernode after pivoting, local indices, at `begin[s]..`.
    pivots: Vec<usize>,
    /// Contribution blocks waiting for their parent (kept for its capacity).
    pending: Vec<f64>,
    /// How the numeric factorisation is split between threads.
    plan: Task,
}

/// Rows `from..from + len` below a child's own columns go to rows `to..to + len` of its
/// parent's front.
#[derive(Clone, Copy)]
struct Run {
    from: usize,
    to: usize,
    len: usize,
}

/// The elimination tree of the supernodes, to split the factorisation into [`Task`]s.
struct Plan<'a> {
    /// Per supernode: (rows m, columns w) of its front; its children.
    shapes: &'a [(usize, usize)],
    child_ptr: &'a [usize],
    children: &'a [usize],
    /// Per supernode: flops of its subtree, and the subtree's first supernode (postorder).
    subtree: Vec<f64>,
    first: Vec<usize>,
    /// Subtrees with less work than this are not split further.
    threshold: f64,
}

impl<'a> Plan<'a> {
    /// Flops of a supernode of m rows and w columns (r = m − w): ⅔w³ (dense LU) + 2w²r (the
    /// two triangular solves) + 2wr² (the update of the contribution block).
    fn flops((m, w): (usize, usize)) -> f64 {
        let (w, r) = (w as f64, (m - w) as f64);
        2.0 / 3.0 * w * w * w + 2.0 * w * w * r + 2.0 * w * r * r
    }

    fn new(shapes: &'a [(usize, usize)], parents: &[Option<usize>], child_ptr: &'a [usize], children: &'a [usize]) -> Self {
        let n = shapes.len();
        let (mut subtree, mut first): (Vec<f64>, Vec<usize>) = (shapes.iter().map(|&x| Self::flops(x)).collect(), (0..n).collect());
        for s in 0..n {
            if let Some(p) = parents[s] {
                subtree[p] += subtree[s];
                first[p] = first[p].min(first[s]);
            }
        }
        let total: f64 = (0..n).filter(|&s| parents[s].is_none()).map(|s| subtree[s]).sum();
        Self { shapes, child_ptr, children, subtree, first, threshold: total / 16.0 }
    }

    fn kids(&self, s: usize) -> &'a [usize] {
        &self.children[self.child_ptr[s]..self.child_ptr[s + 1]]
    }

    /// The task of the consecutive sibling subtrees rooted at `roots`: two parts with about
    /// half the work each if there are several roots; for one root, the chain of single
    /// children below it as the task's own supernodes after one part for the subtrees where
    /// the chain branches; no parts below [`Plan::threshold`].
    fn task(&self, roots: &[usize]) -> Task {
        let Some(&last) = roots.last() else { return self.leaf(0..0) };
        let span = self.first[roots[0]]..last + 1;
        let work: f64 = roots.iter().map(|&r| self.subtree[r]).sum();
        if work < self.threshold {
            return self.leaf(span);
        }
        if roots.len() > 1 {
            let mut before = 0.0;
            let half = roots[..roots.len() - 1].iter().position(|&r| {
                before += self.subtree[r];
                2.0 * before >= work
            });
            let k = half.map_or(roots.len() - 1, |k| k + 1);
            return Task { start: span.start, range: span.end..span.end, parts: vec![self.task(&roots[..k]), self.task(&roots[k..])], workspace: self.workspace(span.end..span.end) };
        }
        let mut bottom = last;
        while let [only] = self.kids(bottom) {
            bottom = *only;
        }
        if self.kids(bottom).is_empty() {
            return self.leaf(span);
        }
        Task { start: span.start, range: bottom..last + 1, parts: vec![self.task(self.kids(bottom))], workspace: self.workspace(bottom..last + 1) }
    }

    fn leaf(&self, range: std::ops::Range<usize>) -> Task {
        Task { start: range.start, range: range.clone(), parts: Vec::new(), workspace: self.workspace(range) }
    }

    /// Scratch for the supernodes `range`.
    fn workspace(&self, range: std::ops::Range<usize>) -> std::sync::Mutex<Workspace> {
        let shapes = &self.shapes[range];
        let max_front = shapes.iter().map(|s| s.0).max().unwrap_or(0);
        let max_rest = shapes.iter().map(|&(m, w)| m * (m - w)).max().unwrap_or(0);
        std::sync::Mutex::new(Workspace {
            pending: Vec::new(),
            front: vec![0.0; max_rest],
            order: vec![0; 2 * max_front],
            swap: vec![0.0; max_front],
            stack: MemBuffer::new(lu_in_place_scratch::<usize, f64>(max_front, max_front, Par::Seq, Default::default())),
        })
    }
}

/// Scratch of the factorisation of some supernodes: the contribution blocks of a task's second
/// part, the front's last m − w columns, and scratch of the dense LU.
struct Workspace {
    pending: Vec<f64>,
    front: Vec<f64>,
    order: Vec<usize>,
    swap: Vec<f64>,
    stack: MemBuffer,
}

/// A share of the numeric factorisation: the supernodes `start..range.end`, in postorder: first
/// the subtrees of `parts` (none, one, or two independent ones, run in parallel), then the
/// supernodes `range` in order, whose children are in the parts. Every supernode is computed
/// exactly as in a serial postorder loop, so the factors do not depend on the threads.
struct Task {
    start: usize,
    range: std::ops::Range<usize>,
    parts: Vec<Task>,
    workspace: std::sync::Mutex<Workspace>,
}

impl BlockLu {
    fn new(pattern: &SymbolicSparseColMat<usize>) -> Result<Self, LinearError> {
        let error = |e: faer::sparse::FaerError| LinearError::Factorisation(format!("{e:?}"));
        let params = CholeskySymbolicParams { supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL, ..Default::default() };
        let cholesky = factorize_symbolic_cholesky(pattern.as_ref(), Side::Lower, SymmetricOrdering::Amd, params).map_err(error)?;
        let SymbolicCholeskyRaw::Supernodal(supernodal) = cholesky.raw() else { unreachable!("supernodal forced") };
        let n = pattern.nrows();
        let perm = cholesky.perm().map_or_else(|| (0..n).collect(), |p| p.arrays().0.to_vec());
        let n_super = supernodal.n_supernodes();
        let mut begin = supernodal.supernode_begin().to_vec();
        begin.push(n);
        let (mut ptr, mut rows) = (vec![0], Vec::new());
        for s in 0..n_super {
            let mut below = supernodal.supernode(s).pattern().to_vec();
            below.sort_unstable();
            rows.extend(begin[s]..begin[s + 1]);
            rows.extend(below);
            ptr.push(rows.len());
        }
        let mut owner = vec![0; n];
        for s in 0..n_super {
            owner[begin[s]..begin[s + 1]].fill(s);
        }
        let front = |s: usize| &rows[ptr[s]..ptr[s + 1]];
        let local = |s: usize, i: usize| front(s).binary_search(&i).expect("row in the front");
        let width = |s: usize| begin[s + 1] - begin[s];
        let parent = |s: usize| front(s).get(width(s)).map(|&i| owner[i]);
        let mut child_ptr = vec![0; n_super + 1];
        for s in 0..n_super {
            if let Some(p) = parent(s) {
                child_ptr[p + 1] += 1;
            }
        }
        for s in 0..n_super {
            child_ptr[s + 1] += child_ptr[s];
        }
        let mut children = vec![0; child_ptr[n_super]];
        let mut next = child_ptr.clone();
        let mut relative = vec![0; rows.len()];
        for s in 0..n_super {
            if let Some(p) = parent(s) {
                children[next[p]] = s;
                next[p] += 1;
                for k in ptr[s] + width(s)..ptr[s + 1] {
                    relative[k] = local(p, rows[k]);
                }
            }
        }
        let (mut runs, mut run_ptr): (Vec<Run>, _) = (Vec::new(), vec![0]);
        for s in 0..n_super {
            let below = &relative[ptr[s] + width(s)..ptr[s + 1]];
            let first = runs.len();
            for (k, &to) in below.iter().enumerate() {
                match runs[first..].last_mut() {
                    Some(run) if run.to + run.len == to && run.from + run.len == k => run.len += 1,
                    _ => runs.push(Run { from: k, to, len: 1 }),
                }
            }
            run_ptr.push(runs.len());
        }
        // The multifrontal stack needs each supernode's children on top of it: a postorder.
        let mut stack = Vec::new();
        for s in 0..n_super {
            let k = child_ptr[s + 1] - child_ptr[s];
            if stack.len() < k || stack[stack.len() - k..] != children[child_ptr[s]..child_ptr[s + 1]] {
                return Err(LinearError::Factorisation("supernodes not in postorder".into()));
            }
            stack.truncate(stack.len() - k);
            if parent(s).is_some() {
                stack.push(s);
            }
        }
        let mut inverse = vec![0; n];
        for (new, &old) in perm.iter().enumerate() {
            inverse[old] = new;
        }
        let mut entries: Vec<(usize, usize, usize)> = Vec::with_capacity(pattern.compute_nnz());
        for j in 0..n {
            for k in pattern.col_ptr()[j]..pattern.col_ptr()[j + 1] {
                let (pi, pj) = (inverse[pattern.row_idx()[k]], inverse[j]);
                let s = owner[pi.min(pj)];
                entries.push((s, k, local(s, pi) + local(s, pj) * front(s).len()));
            }
        }
        entries.sort_unstable();
        let mut entry_ptr = vec![0; n_super + 1];
        for &(s, ..) in &entries {
            entry_ptr[s + 1] += 1;
        }
        let mut value_ptr = vec![0];
        for s in 0..n_super {
            entry_ptr[s + 1] += entry_ptr[s];
            let (m, w) = (front(s).len(), width(s));
            value_ptr.push(value_ptr[s] + m * w + w * (m - w));
        }
        let shapes: Vec<(usize, usize)> = (0..n_super).map(|s| (front(s).len(), width(s))).collect();
        let parents: Vec<Option<usize>> = (0..n_super).map(parent).collect();
        let plan = Plan::new(&shapes, &parents, &child_ptr, &children).task(&(0..n_super).filter(|&s| parents[s].is_none()).collect::<Vec<_>>());
        Ok(Self {
            perm,
            entries: entries.into_iter().map(|(_, k, at)| (k, at)).collect(),
            entry_ptr,
            values: vec![0.0; value_ptr[n_super]],
            value_ptr,
            pivots: vec![0; n],
            pending: Vec::new(),
            plan,
            begin,
            ptr,
            rows,
            child_ptr,
            children,
            relative,
            runs,
            run_ptr,
        })
    }

    /// Numeric factorisation of A (values in the order of the pattern given to `new`), running
    /// the [`Task`]s of `plan`.
    fn factorise(&mut self, a: &[f64]) {
        let (mut values, mut pivots, mut stack) = (std::mem::take(&mut self.values), std::mem::take(&mut self.pivots), std::mem::take(&mut self.pending));
        stack.clear();
        self.run(&self.plan, a, &mut values, &mut pivots, &mut stack);
        (self.values, self.pivots, self.pending) = (values, pivots, stack);
    }

    /// Runs `task`: its parts (two of them in parallel, the first one's contribution blocks
    /// then the second one's pushed on `stack`, as a serial postorder loop would leave them),
    /// then its own supernodes. `values` and `pivots` start at the task's first supernode.
    fn run(&self, task: &Task, a: &[f64], values: &mut [f64], pivots: &mut [usize], stack: &mut Vec<f64>) {
        let mut guard = task.workspace.lock().expect("no panic while held");
        let workspace = &mut *guard;
        let split = |s: usize| (self.value_ptr[s] - self.value_ptr[task.start], self.begin[s] - self.begin[task.start]);
        let (own_values, own_pivots) = split(task.range.start);
        let (values_before, values) = values.split_at_mut(own_values);
        let (pivots_before, pivots) = pivots.split_at_mut(own_pivots);
        match &task.parts[..] {
            [] => {}
            [only] => self.run(only, a, values_before, pivots_before, stack),
            [first, second] => {
                let (v, p) = split(second.start);
                let (first_values, second_values) = values_before.split_at_mut(v);
                let (first_pivots, second_pivots) = pivots_before.split_at_mut(p);
                let second_stack = &mut workspace.pending;
                second_stack.clear();
                rayon::join(|| self.run(first, a, first_values, first_pivots, stack), || self.run(second, a, second_values, second_pivots, second_stack));
                stack.extend_from_slice(second_stack);
            }
            _ => unreachable!("a task has at most two parts"),
        }
        for s in task.range.clone() {
            let (v, p) = (self.value_ptr[s] - self.value_ptr[task.range.start], self.begin[s] - self.begin[task.range.start]);
            let w = self.begin[s + 1] - self.begin[s];
            self.factorise_supernode(s, a, &mut values[v..v + self.value_ptr[s + 1] - self.value_ptr[s]], &mut pivots[p..p + w], stack, workspace);
        }
    }

    /// Supernode s: its front (its rows × its rows) is assembled from A and the contribution
    /// blocks of its children (the top of `stack`), its first w columns in place in `values`
    /// (they become L₁₁\U₁₁ over L₂₁, then U₁₂ by rows follows), the others in the workspace's
    /// `front`; its own contribution block is pushed on `stack`, its row order goes to `pivots`.
    fn factorise_supernode(&self, s: usize, a: &[f64], values: &mut [f64], pivots: &mut [usize], stack: &mut Vec<f64>, workspace: &mut Workspace) {
        let (w, m) = (self.begin[s + 1] - self.begin[s], self.ptr[s + 1] - self.ptr[s]);
        let r = m - w;
        let (panel, upper) = values.split_at_mut(m * w);
        let rest = &mut workspace.front[..m * r];
        panel.fill(0.0);
        rest.fill(0.0);
        for &(k, at) in &self.entries[self.entry_ptr[s]..self.entry_ptr[s + 1]] {
            *if at < m * w { &mut panel[at] } else { &mut rest[at - m * w] } += a[k];
        }
        // The children's contribution blocks are the top of the stack (postorder).
        let children = &self.children[self.child_ptr[s]..self.child_ptr[s + 1]];
        let below = |c: usize| &self.relative[self.ptr[c] + self.begin[c + 1] - self.begin[c]..self.ptr[c + 1]];
        let mut at = stack.len() - children.iter().map(|&c| below(c).len().pow(2)).sum::<usize>();
        let start = at;
        for &c in children {
            let relative = below(c);
            let runs = &self.runs[self.run_ptr[c]..self.run_ptr[c + 1]];
            for (&rj, column) in relative.iter().zip(stack[at..].chunks_exact(relative.len())) {
                let target = if rj < w { &mut panel[rj * m..][..m] } else { &mut rest[(rj - w) * m..][..m] };
                for run in runs {
                    for (t, &v) in target[run.to..run.to + run.len].iter_mut().zip(&column[run.from..run.from + run.len]) {
                        *t += v;
                    }
                }
            }
            at += relative.len().pow(2);
        }
        stack.truncate(start);
        // F₁₁ = Pᵀ L₁₁ U₁₁, pivoting among the supernode's own rows only; U₁₂ = L₁₁⁻¹ P F₁₂,
        // L₂₁ = F₂₁ U₁₁⁻¹ and the contribution F₂₂ − L₂₁ U₁₂ for the parent.
        let (f1, f21) = MatMut::from_column_major_slice_with_stride_mut(panel, m, w, m).split_at_row_mut(w);
        let (mut f11, mut f21) = (f1, f21);
        let (order, order_inverse) = workspace.order.split_at_mut(w);
        lu_in_place(f11.rb_mut(), order, &mut order_inverse[..w], Par::Seq, MemStack::new(&mut workspace.stack), Default::default());
        pivots.copy_from_slice(order);
        for column in rest.chunks_exact_mut(m) {
            workspace.swap[..w].copy_from_slice(&column[..w]);
            for (x, &p) in column.iter_mut().zip(order.iter()) {
                *x = workspace.swap[p];
            }
        }
        let (mut f12, f22) = MatMut::from_column_major_slice_with_stride_mut(rest, m, r, m).split_at_row_mut(w);
        solve_unit_lower_triangular_in_place(f11.rb(), f12.rb_mut(), Par::Seq);
        solve_lower_triangular_in_place(f11.rb().transpose(), f21.rb_mut().transpose_mut(), Par::Seq);
        matmul(f22, Accum::Add, f21.rb(), f12.rb(), -1.0, Par::Seq);
        for (i, row) in upper.chunks_exact_mut(r.max(1)).enumerate().take(w) {
            for (k, u) in row.iter_mut().enumerate() {
                *u = rest[i + k * m];
            }
        }
        for column in rest.chunks_exact(m) {
            stack.extend_from_slice(&column[w..]);
        }
    }

    /// Solves A x = b in place (`y` holds b on entry, x on return); `work`: n scratch values.
    fn solve(&self, y: &mut [f64], work: &mut [f64]) {
        for (k, &old) in self.perm.iter().enumerate() {
            work[k] = y[old];
        }
        let x = work;
        let mut t = vec![0.0; self.begin.windows(2).map(|b| b[1] - b[0]).max().unwrap_or(0)];
        let mut gathered = vec![0.0; (0..self.begin.len() - 1).map(|s| self.ptr[s + 1] - self.ptr[s]).max().unwrap_or(0)];
        for s in 0..self.begin.len() - 1 {
            let (b, w, m) = (self.begin[s], self.begin[s + 1] - self.begin[s], self.ptr[s + 1] - self.ptr[s]);
            let l = &self.values[self.value_ptr[s]..][..m * w];
            let below = &self.rows[self.ptr[s] + w..self.ptr[s + 1]];
            for (ti, &p) in t.iter_mut().zip(&self.pivots[b..b + w]) {
                *ti = x[b + p];
            }
            let g = &mut gathered[..m - w];
            g.fill(0.0);
            for j in 0..w {
                let (done, rest) = t[..w].split_at_mut(j + 1);
                for (ti, &lij) in rest.iter_mut().zip(&l[j * m + j + 1..j * m + w]) {
                    *ti -= lij * done[j];
                }
                for (gi, &lij) in g.iter_mut().zip(&l[w + j * m..(j + 1) * m]) {
                    *gi += lij * done[j];
                }
            }
            for (&r, &gi) in below.iter().zip(g.iter()) {
                x[r] -= gi;
            }
            x[b..b + w].copy_from_slice(&t[..w]);
        }
        for s in (0..self.begin.len() - 1).rev() {
            let (b, w, m) = (self.begin[s], self.begin[s + 1] - self.begin[s], self.ptr[s + 1] - self.ptr[s]);
            let l = &self.values[self.value_ptr[s]..][..m * w];
            let upper = &self.values[self.value_ptr[s] + m * w..self.value_ptr[s + 1]];
            let below = &self.rows[self.ptr[s] + w..self.ptr[s + 1]];
            let g = &mut gathered[..m - w];
            for (gi, &r) in g.iter_mut().zip(below) {
                *gi = x[r];
            }
            for i in 0..w {
                t[i] = x[b + i] - dot(&upper[i * (m - w)..][..m - w], g);
            }
            for j in (0..w).rev() {
                t[j] /= l[j + j * m];
                let (rest, done) = t[..w].split_at_mut(j);
                for (ti, &lij) in rest.iter_mut().zip(&l[j * m..j * m + j]) {
                    *ti -= lij * done[0];
                }
            }
            x[b..b + w].copy_from_slice(&t[..w]);
        }
        for (k, &old) in self.perm.iter().enumerate() {
            y[old] = x[k];
        }
    }

    /// Flops of the supernodes of `task` and of its longest chain of dependent work (the time
    /// on unlimited threads).
    #[cfg(test)]
    fn work_and_span(&self, task: &Task) -> (f64, f64) {
        let own: f64 = task.range.clone().map(|s| Plan::flops((self.ptr[s + 1] - self.ptr[s], self.begin[s + 1] - self.begin[s]))).sum();
        task.parts.iter().map(|p| self.work_and_span(p)).fold((own, own), |(w, s), (pw, ps)| (w + pw, s.max(own + ps)))
    }

    /// Stored entries of L and U.
    #[cfg(test)]
    fn fill(&self) -> usize {
        self.values.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::element::ElementData;
    use crate::mesh::rectangle;
    use std::time::Instant;

    /// A Jacobian like the bench's cavity (1 × 1, Re = 100, walls fixed, one pressure pinned), or
    /// like a coupled run's tank (0.4 × 0.15 water, slip walls, open top, a porous column with
    /// friction in the corner).
    fn jacobian(n: usize, coupled: bool) -> System {
        jacobian_in_parts(n, coupled, None, System::assemble)
    }

    type Assembly = fn(&mut System, &Mesh, &[Element], &Physics, &[f64], &[bool], &[f64]);

    /// [`jacobian`] assembled by `assemble` in `parts` parts (default: one per core).
    fn jacobian_in_parts(n: usize, coupled: bool, parts: Option<usize>, assemble: Assembly) -> System {
        let mesh = if coupled { rectangle([0.0, 0.0], 0.4, 0.15, n, 3 * n / 8) } else { rectangle([0.0, 0.0], 1.0, 1.0, n, n) };
        let physics = Physics { rho: if coupled { 1000.0 } else { 1.0 }, eta: 0.01, gravity: [0.0, -9.81], dt: 0.01, advection: true, solid_pressure: coupled };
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

    /// The factorisation split into parallel tasks gives the factors of the serial postorder
    /// loop, bit for bit.
    #[test]
    fn parallel_factorisation_is_the_serial_one() {
        let system = jacobian(40, false);
        let mut lu = BlockLu::new(&system.pattern).unwrap();
        assert!(lu.plan.parts.len() + lu.plan.parts.iter().map(|p| p.parts.len()).sum::<usize>() >= 2, "no parallel parts");
        lu.factorise(&system.values);
        let parallel: Vec<u64> = lu.values.iter().map(|v| v.to_bits()).collect();
        let n = lu.begin.len() - 1;
        let shapes: Vec<(usize, usize)> = (0..n).map(|s| (lu.ptr[s + 1] - lu.ptr[s], lu.begin[s + 1] - lu.begin[s])).collect();
        let mut parents = vec![None; n];
        for s in 0..n {
            for &c in &lu.children[lu.child_ptr[s]..lu.child_ptr[s + 1]] {
                parents[c] = Some(s);
            }
        }
        lu.plan = Plan::new(&shapes, &parents, &lu.child_ptr, &lu.children).leaf(0..n);
        lu.values.fill(0.0);
        lu.factorise(&system.values);
        assert!(lu.values.iter().zip(&parallel).all(|(v, &p)| v.to_bits() == p));
    }

    /// The block LU solves cavity- and tank-like Jacobians to round-off, with whole nodes in
    /// every supernode, bit for bit the same when repeated, and agrees with faer's LU.
    #[test]
    fn block_lu_solves_jacobians() {
        for coupled in [false, true] {
            let mut system = jacobian(16, coupled);
            let lu = BlockLu::new(&system.pattern).unwrap();
            for s in 0..lu.begin.len() - 1 {
                let mut nodes: Vec<usize> = lu.perm[lu.begin[s]..lu.begin[s + 1]].iter().map(|&i| i / 3).collect();
                nodes.sort_unstable();
                assert!(nodes.chunks(3).all(|c| c.len() == 3 && c[0] == c[2]), "supernode {s} splits a node");
            }
            let b = system.residual.clone();
            system.solve().unwrap();
            let x = system.residual.clone();
            assert!(system.accurate(), "block LU not accurate");
            system.residual.copy_from_slice(&b);
            system.solve().unwrap();
            assert!(system.residual.iter().zip(&x).all(|(a, b)| a.to_bits() == b.to_bits()), "not deterministic");
            system.rhs.copy_from_slice(&b);
            let faer = Lu::try_new_with_symbolic(SymbolicLu::try_new(system.pattern.as_ref()).unwrap(), SparseColMatRef::new(system.pattern.as_ref(), &system.values)).unwrap();
            faer.solve_in_place(MatMut::from_column_major_slice_mut(&mut system.rhs, system.n_dofs, 1));
            let scale = system.rhs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(x.iter().zip(&system.rhs).all(|(a, b)| (a + b).abs() <= 1e-9 * scale), "block LU and faer's LU differ");
        }
    }

    /// Fastest of three: faer's sparse LU (as this solver used before the block LU) and the block
    /// LU, symbolic + numeric factorisation, solve, stored factor entries, residual.
    /// `SIDES=25,49,99,199 cargo test --release -p fluid --lib lu_timings -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn lu_timings() {
        let sides: Vec<usize> = std::env::var("SIDES").map_or(vec![25, 49, 99], |s| s.split(',').map(|v| v.parse().unwrap()).collect());
        let ms = |t: Instant| 1e3 * t.elapsed().as_secs_f64();
        for coupled in [false, true] {
            for &side in &sides {
                let mut system = jacobian(side, coupled);
                let (n, b) = (system.n_dofs, system.residual.clone());
                let relative_residual = |s: &mut System, x: &[f64]| {
                    s.residual.copy_from_slice(x);
                    s.rhs.copy_from_slice(&b);
                    s.accurate();
                    s.work.iter().map(|v| v * v).sum::<f64>().sqrt() / b.iter().map(|v| v * v).sum::<f64>().sqrt()
                };
                eprintln!("{} {n} unknowns, {} non-zeros", if coupled { "tank" } else { "cavity" }, system.nnz());
                let t = Instant::now();
                let symbolic = SymbolicLu::try_new(system.pattern.as_ref()).unwrap();
                let (symbolic_ms, mut best, mut x) = (ms(t), [f64::MAX; 2], b.clone());
                for _ in 0..3 {
                    let t = Instant::now();
                    let lu = Lu::try_new_with_symbolic(symbolic.clone(), SparseColMatRef::new(system.pattern.as_ref(), &system.values)).unwrap();
                    best[0] = best[0].min(ms(t));
                    x.copy_from_slice(&b);
                    let t = Instant::now();
                    lu.solve_in_place(MatMut::from_column_major_slice_mut(&mut x, n, 1));
                    best[1] = best[1].min(ms(t));
                }
                eprintln!("  faer LU   symbolic {symbolic_ms:7.1} ms, numeric {:7.2} ms, solve {:6.2} ms, residual {:.0e}", best[0], best[1], relative_residual(&mut system, &x));
                let t = Instant::now();
                let mut lu = BlockLu::new(&system.pattern).unwrap();
                let (symbolic_ms, mut best, mut work) = (ms(t), [f64::MAX; 2], vec![0.0; n]);
                for _ in 0..3 {
                    let t = Instant::now();
                    lu.factorise(&system.values);
                    best[0] = best[0].min(ms(t));
                    x.copy_from_slice(&b);
                    let t = Instant::now();
                    lu.solve(&mut x, &mut work);
                    best[1] = best[1].min(ms(t));
                }
                eprintln!("  block LU  symbolic {symbolic_ms:7.1} ms, numeric {:7.2} ms, solve {:6.2} ms, residual {:.0e}, L+U {} entries, {:.0} Mflop, {:.0} on the critical path", best[0], best[1], relative_residual(&mut system, &x), lu.fill(), 1e-6 * lu.work_and_span(&lu.plan).0, 1e-6 * lu.work_and_span(&lu.plan).1);
            }
        }
    }
}
