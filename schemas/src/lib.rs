//! Message types exchanged between the Grainflow processes (granular, fluid, coupler).
//!
//! The `#[repr(C)]`, versioned messages of the co-simulation protocol (particle state, porosity,
//! interaction forces, step commands) land here with the coupling (issue 4); this crate depends
//! on no other crate of the workspace, so that an external solver needs nothing else.
