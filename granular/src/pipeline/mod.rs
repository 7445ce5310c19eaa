//! The time-stepping pipeline: broad phase, narrow phase, contact solve and integration.

mod broad_phase;
mod world;

pub use broad_phase::{BroadPhase, Candidate};
pub use world::{FrictionTable, RestCriterion, StepStats, World, WorldSettings};
