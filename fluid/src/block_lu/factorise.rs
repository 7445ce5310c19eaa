//! The numeric factorisation, multifrontal (Duff & Reid, ACM TOMS 9, 1983): in postorder, each
//! supernode's front is assembled from A and its children's contribution blocks (extend-add),
//! its first w columns are factorised densely, and its contribution block, the Schur
//! complement F₂₂ − L₂₁ U₁₂, is pushed on a stack for its parent. The tasks of the plan run
//! in parallel, and each supernode is computed exactly as in a serial postorder loop, so the
//! factors are the same bits whatever the number of threads.

use super::plan::{Task, Workspace};
use super::BlockLu;
use faer::dyn_stack::MemStack;
use faer::linalg::lu::partial_pivoting::factor::lu_in_place;
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_unit_lower_triangular_in_place};
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, MatMut, Par};

impl BlockLu {
    /// Numeric factorisation of A (values in the order of the pattern given to `new`), running
    /// the [`Task`]s of `plan`.
    pub(crate) fn factorise(&mut self, a: &[f64]) {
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
}
