//! Multifrontal sparse LU of a structurally symmetric matrix, P A Pᵀ = L U, on the supernodes
//! of the Cholesky structure of A: the multifrontal method of Duff & Reid (ACM TOMS 9, 1983;
//! surveyed by Liu, SIAM Review 34, 1992), on faer's AMD ordering (Amestoy, Davis & Duff,
//! SIAM J. Matrix Anal. Appl. 17, 1996), symbolic Cholesky and dense kernels
//! (docs/design.md §3.4).
//!
//! - [`symbolic`]: the analysis of the pattern, once: ordering, supernodes, fronts, the
//!   elimination tree and the maps of the extend-add.
//! - [`plan`]: the split of the elimination tree into tasks that run in parallel.
//! - [`factorise`]: the numeric factorisation, supernode by supernode in postorder.
//! - [`solve`]: the forward and back substitutions.
//!
//! The three unknowns of a node have identical columns, so AMD keeps them together and every
//! supernode holds whole nodes: its diagonal block contains each node's full (v_x, v_y, p)
//! block, and partial pivoting restricted to the supernode's rows (as in PARDISO, Schenk &
//! Gärtner, FGCS 20, 2004) handles the small PSPG pressure diagonal without changing the
//! structure. The fill is that of a Cholesky factor of A, twice. faer's sparse LU pivots over
//! all rows, so it sizes L and U by the Cholesky factor of AᵀA (COLAMD order), several times
//! these entries, and on small systems it picks its slow simplicial variant. A solve whose
//! residual shows that the restricted pivoting was not enough is redone by the caller with
//! faer's LU ([`crate::system::System::solve`]).

mod factorise;
mod plan;
mod solve;
mod symbolic;
#[cfg(test)]
mod tests;

use plan::Task;

/// The symbolic structure and the numeric factors: the supernodes' fronts, their elimination
/// tree and extend-add maps, and per supernode its block of L and U and its row order.
pub(crate) struct BlockLu {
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
