//! The symbolic analysis, once per pattern: AMD ordering and supernodal Cholesky structure of A
//! (faer), each supernode's front rows, the supernodal elimination tree (a supernode's parent
//! owns the first row below its columns), the runs of the extend-add, and where each entry of
//! A lands in a front.

use super::plan::Plan;
use super::{BlockLu, Run};
use crate::system::LinearError;
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholeskyRaw, SymmetricOrdering};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::SymbolicSparseColMat;
use faer::Side;

impl BlockLu {
    /// Analyses the pattern of A. The supernodal structure is forced (faer would pick its
    /// simplicial one for small matrices, which has no supernodes to build fronts on); entry
    /// (i, j) of A goes to the front of the supernode owning column min(P i, P j), the first
    /// to eliminate it. Fails if faer's supernodes are not in postorder, the order in which
    /// the multifrontal stack holds each supernode's children.
    pub(crate) fn new(pattern: &SymbolicSparseColMat<usize>) -> Result<Self, LinearError> {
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
}
