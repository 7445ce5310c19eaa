//! The parallel schedule of the numeric factorisation. Subtrees of the supernodal elimination
//! tree that do not contain each other are independent (tree parallelism; Liu, SIAM Review 34,
//! 1992): sibling subtrees are split into two halves of about equal flops, run with
//! `rayon::join`, down to subtrees of 1/16 of the total work, which run serially because
//! smaller tasks would cost more in hand-overs and scratch than they save.

use faer::dyn_stack::MemBuffer;
use faer::linalg::lu::partial_pivoting::factor::lu_in_place_scratch;
use faer::Par;

/// The elimination tree of the supernodes, to split the factorisation into [`Task`]s.
pub(super) struct Plan<'a> {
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
    /// Flops of a supernode of m rows and w columns (r = m − w), the standard dense counts:
    /// ⅔w³ (LU of the w × w block) + 2w²r (the two triangular solves for U₁₂ and L₂₁) + 2wr²
    /// (the update of the r × r contribution block).
    pub(super) fn flops((m, w): (usize, usize)) -> f64 {
        let (w, r) = (w as f64, (m - w) as f64);
        2.0 / 3.0 * w * w * w + 2.0 * w * w * r + 2.0 * w * r * r
    }

    /// Each supernode's subtree flops and first supernode, in one pass in index order (a
    /// postorder: children before their parent).
    pub(super) fn new(shapes: &'a [(usize, usize)], parents: &[Option<usize>], child_ptr: &'a [usize], children: &'a [usize]) -> Self {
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
    pub(super) fn task(&self, roots: &[usize]) -> Task {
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

    pub(super) fn leaf(&self, range: std::ops::Range<usize>) -> Task {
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
/// part, the front's last m − w columns, and scratch of the dense LU. One per task, so that
/// parallel tasks never share scratch.
pub(super) struct Workspace {
    pub(super) pending: Vec<f64>,
    pub(super) front: Vec<f64>,
    pub(super) order: Vec<usize>,
    pub(super) swap: Vec<f64>,
    pub(super) stack: MemBuffer,
}

/// A share of the numeric factorisation: the supernodes `start..range.end`, in postorder: first
/// the subtrees of `parts` (none, one, or two independent ones, run in parallel), then the
/// supernodes `range` in order, whose children are in the parts. Every supernode is computed
/// exactly as in a serial postorder loop, so the factors do not depend on the threads.
pub(super) struct Task {
    pub(super) start: usize,
    pub(super) range: std::ops::Range<usize>,
    pub(super) parts: Vec<Task>,
    pub(super) workspace: std::sync::Mutex<Workspace>,
}

