//! The time-stepping pipeline: broad phase, narrow phase, contact solve and integration.

mod broad_phase;
mod warm;
mod world;

pub use broad_phase::{BroadPhase, Candidate};
pub use warm::SubstepForces;
pub use world::{FrictionTable, RestCriterion, StepStats, Warm, World, WorldSettings};
