//! The participant contract: what a solver library implements to take part in a coupled run, in
//! the spirit of preCICE's initialize → advance → finalize (docs/design.md §6).
//!
//! A coupled step is a fixed sequence of [`Phase`]s, each run by one solver: it takes at most one
//! message of the other solver and publishes its own. [`Phase::of_step`] is the only place that
//! order is written; the process adapters' serve loop ([`crate::serve`]), the coupler's
//! in-process driver, the coupler's wait for a step's end and the replay's causality all read
//! it. A solver library never sees the transport: it gets an [`Input`] and fills an [`Outbox`].

use crate::protocol::*;
use crate::timing::Timing;

/// One phase of a coupled run. Before step 0 (after START) come [`Phase::START`]; each step n
/// then runs [`Phase::of_step`] in that order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Granular: publishes the initial grains, particles(0, final).
    GrainsStart,
    /// Fluid: takes particles(0, final): porosity φ⁰, the fluid at rest, frame 0.
    FluidStart,
    /// Fluid: particles(n, final) (at n = 0 those of [`Phase::FluidStart`]) → the fluid step,
    /// porosity(n) and forces(n), predicted with the predictor–corrector, else final.
    Flow,
    /// Granular, predictor–corrector only: forces(n, predicted) → a copy of the grains advanced
    /// with them, particles(n + 1, predicted).
    Predict,
    /// Fluid, predictor–corrector only: particles(n + 1, predicted) → the step re-solved with
    /// them, forces(n, final) = α f₀ + (1 − α) f₁.
    Correct,
    /// Granular: forces(n, final) (immersed runs only) → the grains' step, particles(n + 1, final).
    Advance,
}

/// A message of a run, named by its topic, step and phase (`PHASE_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    Particles { step: u64, phase: u32 },
    Porosity { step: u64 },
    Forces { step: u64, phase: u32 },
}

impl Slot {
    /// The topic's name, as in the log and in error messages.
    pub fn topic(self) -> &'static str {
        match self {
            Slot::Particles { .. } => "particles",
            Slot::Porosity { .. } => "porosity",
            Slot::Forces { .. } => "forces",
        }
    }
}

impl Phase {
    /// The phases after START, before step 0.
    pub const START: [Phase; 2] = [Phase::GrainsStart, Phase::FluidStart];

    /// The phases of a step whose STEP command carries `flags` (`FLAG_*`), in order: a dry step is
    /// the grains' advance alone; an immersed one starts with the fluid, and the
    /// predictor–corrector inserts the prediction and the correction.
    pub fn of_step(flags: u32) -> impl Iterator<Item = Phase> {
        let fluid = flags & FLAG_FLUID != 0;
        let corrector = fluid && flags & FLAG_PREDICTOR_CORRECTOR != 0;
        [(Phase::Flow, fluid), (Phase::Predict, corrector), (Phase::Correct, corrector), (Phase::Advance, true)].into_iter().filter_map(|(p, on)| on.then_some(p))
    }

    /// Who runs this phase.
    pub fn role(self) -> Role {
        match self {
            Phase::GrainsStart | Phase::Predict | Phase::Advance => Role::Granular,
            Phase::FluidStart | Phase::Flow | Phase::Correct => Role::Fluid,
        }
    }

    /// The message this phase of step `step` takes, if any.
    pub fn input(self, step: u64, flags: u32) -> Option<Slot> {
        match self {
            Phase::GrainsStart => None,
            Phase::FluidStart => Some(Slot::Particles { step: 0, phase: PHASE_FINAL }),
            Phase::Flow => (step > 0).then_some(Slot::Particles { step, phase: PHASE_FINAL }),
            Phase::Predict => Some(Slot::Forces { step, phase: PHASE_PREDICTED }),
            Phase::Correct => Some(Slot::Particles { step: step + 1, phase: PHASE_PREDICTED }),
            Phase::Advance => (flags & FLAG_FLUID != 0).then_some(Slot::Forces { step, phase: PHASE_FINAL }),
        }
    }

    /// The messages this phase of step `step` publishes, in their order; the last one ends the
    /// phase.
    pub fn outputs(self, step: u64, flags: u32) -> impl Iterator<Item = Slot> {
        let forces = if flags & FLAG_PREDICTOR_CORRECTOR != 0 { PHASE_PREDICTED } else { PHASE_FINAL };
        let slots = match self {
            Phase::GrainsStart => [Some(Slot::Particles { step: 0, phase: PHASE_FINAL }), None],
            Phase::FluidStart => [None, None],
            Phase::Flow => [Some(Slot::Porosity { step }), Some(Slot::Forces { step, phase: forces })],
            Phase::Predict => [Some(Slot::Particles { step: step + 1, phase: PHASE_PREDICTED }), None],
            Phase::Correct => [Some(Slot::Forces { step, phase: PHASE_FINAL }), None],
            Phase::Advance => [Some(Slot::Particles { step: step + 1, phase: PHASE_FINAL }), None],
        };
        slots.into_iter().flatten()
    }

    /// The phase that publishes `slot` in a run whose steps carry `flags`, with its step.
    pub fn producing(slot: Slot, flags: u32) -> Option<(Phase, u64)> {
        let step = match slot {
            Slot::Particles { step, .. } => step.checked_sub(1),
            Slot::Porosity { step } | Slot::Forces { step, .. } => Some(step),
        };
        let start = Phase::START.into_iter().filter(|p| p.outputs(0, flags).any(|s| s == slot)).map(|p| (p, 0));
        let stepped = step.into_iter().flat_map(|n| Phase::of_step(flags).filter(move |p| p.outputs(n, flags).any(|s| s == slot)).map(move |p| (p, n)));
        start.chain(stepped).next()
    }
}

impl Slot {
    /// The message whose arrival lets the phase publishing this one run (its input), if any:
    /// what this message answers.
    pub fn answers(self, flags: u32) -> Option<Slot> {
        Phase::producing(self, flags).and_then(|(phase, step)| phase.input(step, flags))
    }
}

/// The message a phase takes from the other solver.
#[derive(Clone, Copy, Debug)]
pub enum Input<'a> {
    None,
    Particles(&'a ParticlesHeader, &'a [DiskState]),
    Forces(&'a ForcesHeader, &'a [DiskForce]),
}

/// What a phase publishes: each message's header (`None`: not published) and its elements, in
/// buffers reused from step to step. They go out in the order particles, porosity, forces.
#[derive(Clone, Debug, Default)]
pub struct Outbox {
    pub particles: Option<ParticlesHeader>,
    pub disks: Vec<DiskState>,
    pub porosity: Option<PorosityHeader>,
    pub phi: Vec<f64>,
    pub forces: Option<ForcesHeader>,
    pub disk_forces: Vec<DiskForce>,
}

impl Outbox {
    /// Forgets the headers of the last phase (the buffers stay allocated).
    pub fn clear(&mut self) {
        self.particles = None;
        self.porosity = None;
        self.forces = None;
    }
}

/// What a solver says of itself in the handshake (its READY status).
#[derive(Clone, Debug)]
pub struct Ready {
    /// Disks of the run: the granular solver's, 0 for the fluid.
    pub disk_count: u32,
    /// Nodes the porosity is given at: the fluid mesh's, 0 for the grains (or a meshless solver).
    pub node_count: u32,
    pub description: String,
}

/// A participant cannot save or restore its state.
#[derive(Clone, Copy, Debug, thiserror::Error)]
#[error("this solver cannot save or restore its state")]
pub struct Unsupported;

/// A solver's side of a coupled run. Its life: built from its scene (the adapter's job) →
/// [`Participant::ready`] in the handshake → [`Participant::advance`] for each of its phases,
/// [`Participant::write_frame`] after a step with `FLAG_OUTPUT` → [`Participant::finalize`],
/// also after a failure. `advance` must be deterministic: the same inputs give the same bits.
pub trait Participant {
    type Error: std::error::Error + Send + Sync + 'static;
    const ROLE: Role;

    /// Counts and a description for READY.
    fn ready(&self) -> Ready;

    /// Runs `phase` of the step `command` orders (START for the start phases): takes `input`
    /// (what [`Phase::input`] names, already checked against it) and fills `out` with what
    /// [`Phase::outputs`] names.
    fn advance(&mut self, phase: Phase, command: &Command, input: Input<'_>, out: &mut Outbox) -> Result<(), Self::Error>;

    /// Writes an output frame of the current state.
    fn write_frame(&mut self) -> Result<(), Self::Error>;

    /// Ends the run with `status` (`finished` or `failed: …`): last frame, summary. `timing` is
    /// where a process's time went ([`crate::timing::Timing`]), `None` in one process.
    fn finalize(&mut self, status: &str, timing: Option<Timing>) -> Result<(), Self::Error>;

    /// The whole state, to resume from (checkpoints).
    fn save(&self) -> Result<Vec<u8>, Unsupported> {
        Err(Unsupported)
    }

    /// Puts back a state [`Participant::save`] gave.
    fn restore(&mut self, _state: &[u8]) -> Result<(), Unsupported> {
        Err(Unsupported)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMMERSED: u32 = FLAG_FLUID;
    const CORRECTED: u32 = FLAG_FLUID | FLAG_PREDICTOR_CORRECTOR;

    #[test]
    fn a_step_alternates_the_solvers_and_each_input_was_published_before() {
        for flags in [0, IMMERSED, CORRECTED] {
            let step = 3;
            let mut published = vec![Slot::Particles { step, phase: PHASE_FINAL }];
            for phase in Phase::of_step(flags) {
                if let Some(input) = phase.input(step, flags) {
                    assert!(published.contains(&input), "{phase:?} of flags {flags} takes {input:?}, not yet published");
                    assert_ne!(Phase::producing(input, flags).map(|(p, _)| p.role()), Some(phase.role()));
                }
                published.extend(phase.outputs(step, flags));
            }
            assert_eq!(published.last(), Some(&Slot::Particles { step: step + 1, phase: PHASE_FINAL }));
        }
        let phases: Vec<Phase> = Phase::of_step(CORRECTED).collect();
        assert_eq!(phases, [Phase::Flow, Phase::Predict, Phase::Correct, Phase::Advance]);
        assert_eq!(Phase::of_step(0).collect::<Vec<_>>(), [Phase::Advance]);
    }

    #[test]
    fn each_message_has_one_producer_and_answers_its_input() {
        let particles = |step, phase| Slot::Particles { step, phase };
        let forces = |step, phase| Slot::Forces { step, phase };
        assert_eq!(Phase::producing(particles(0, PHASE_FINAL), CORRECTED), Some((Phase::GrainsStart, 0)));
        assert_eq!(Phase::producing(particles(5, PHASE_FINAL), CORRECTED), Some((Phase::Advance, 4)));
        assert_eq!(Phase::producing(particles(5, PHASE_PREDICTED), CORRECTED), Some((Phase::Predict, 4)));
        assert_eq!(Phase::producing(forces(4, PHASE_PREDICTED), CORRECTED), Some((Phase::Flow, 4)));
        assert_eq!(Phase::producing(forces(4, PHASE_FINAL), CORRECTED), Some((Phase::Correct, 4)));
        assert_eq!(Phase::producing(forces(4, PHASE_FINAL), IMMERSED), Some((Phase::Flow, 4)));
        assert_eq!(Phase::producing(forces(4, PHASE_PREDICTED), IMMERSED), None);
        assert_eq!(particles(0, PHASE_FINAL).answers(CORRECTED), None);
        assert_eq!(particles(5, PHASE_FINAL).answers(IMMERSED), Some(forces(4, PHASE_FINAL)));
        assert_eq!(particles(5, PHASE_FINAL).answers(0), None);
        assert_eq!(particles(5, PHASE_PREDICTED).answers(CORRECTED), Some(forces(4, PHASE_PREDICTED)));
        assert_eq!(forces(4, PHASE_FINAL).answers(CORRECTED), Some(particles(5, PHASE_PREDICTED)));
        assert_eq!(forces(4, PHASE_PREDICTED).answers(CORRECTED), Some(particles(4, PHASE_FINAL)));
        assert_eq!(forces(0, PHASE_FINAL).answers(IMMERSED), None);
    }
}
