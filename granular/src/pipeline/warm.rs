//! Warm start of an advance from the sub-step forces of another advance of the same world from
//! the same state. The predictor–corrector (docs/design.md §4.4) advances the grains twice per coupled
//! step: the prediction with the fluid forces f₀, then the final advance with α f₀ + (1 − α) f₁.
//! Both start from the same state with the same sub-steps, so the prediction's converged contact
//! forces of sub-step i are a closer start for the final sub-step i than the final advance's own
//! forces of sub-step i − 1 (the default warm start, docs/design.md §2.2 step 3).

use super::broad_phase::{carry_forces, Candidate};

/// Per sub-step of an advance, every candidate pair with its contact force R = P/Δt at the end
/// of that sub-step (0 for pairs not in contact), sorted by key as the broad phase keeps them.
#[derive(Clone, Debug, Default)]
pub struct SubstepForces {
    substeps: Vec<Vec<Candidate>>,
    /// Sub-steps recorded; `substeps` beyond it are spare allocations.
    len: usize,
}

impl SubstepForces {
    /// Forgets every sub-step (keeps the allocations).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Sub-steps recorded.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends the forces of the sub-step just done.
    pub fn record(&mut self, candidates: &[Candidate]) {
        if self.len == self.substeps.len() {
            self.substeps.push(Vec::new());
        }
        let substep = &mut self.substeps[self.len];
        substep.clear();
        substep.extend_from_slice(candidates);
        self.len += 1;
    }

    /// Sets the warm-start force of every candidate recorded at sub-step `i` to its recorded
    /// force; candidates not recorded there (and every candidate if `i` was not recorded) keep
    /// theirs. Both lists are sorted by key.
    pub fn warm_start(&self, i: usize, candidates: &mut [Candidate]) {
        if i < self.len {
            carry_forces(&self.substeps[i], candidates);
        }
    }
}
