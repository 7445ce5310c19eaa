//! What the Grainflow processes (granular, fluid, coupler) share: file formats now, and the
//! `#[repr(C)]`, versioned messages of the co-simulation protocol (particle state, porosity,
//! interaction forces, step commands) with the coupling (issue 4). This crate depends on no other
//! crate of the workspace, so that an external solver needs nothing else.

pub mod anticipate;
pub mod diff;
pub mod files;
pub mod participant;
pub mod protocol;
pub mod record;
pub mod serve;
pub mod session;
pub mod timing;
pub mod transport;
