//! What the Grainflow processes (granular, fluid, coupler) share: file formats now, and the
//! `#[repr(C)]`, versioned messages of the co-simulation protocol (particle state, porosity,
//! interaction forces, step commands) with the coupling (issue 4). This crate depends on no other
//! crate of the workspace, so that an external solver needs nothing else.
//!
//! Features (both default): `transport`, the iceoryx2 shared-memory transport (modules
//! `transport`, `session`, `serve` and the messages' `ZeroCopySend`) and the command line of a
//! solver process (module `cli`); `record`, the MCAP
//! log of a run (modules `record`, `diff`; implies `transport`). Without them the crate is
//! the messages ([`protocol`]), the files ([`files`]), [`timing`] and [`participant`], for a
//! solver library built without either.

pub mod anticipate;
#[cfg(feature = "transport")]
pub mod cli;
#[cfg(feature = "record")]
pub mod diff;
pub mod files;
pub mod participant;
pub mod protocol;
#[cfg(feature = "record")]
pub mod record;
#[cfg(feature = "transport")]
pub mod serve;
#[cfg(feature = "transport")]
pub mod session;
pub mod timing;
#[cfg(feature = "transport")]
pub mod transport;
