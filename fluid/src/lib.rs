//! Grainflow's fluid solver: unresolved volume-averaged Navier–Stokes with P1–P1 finite
//! elements stabilised by PSPG/SUPG/LSIC (docs/design.md §3). Depends only on `schemas`.

pub mod mesh;
pub mod dual;
pub mod element;
pub mod system;
mod block_lu;
pub mod boundary;
pub mod solver;
pub mod coupling;
pub mod scene;
pub mod output;
pub mod run;
pub mod participant;
#[cfg(feature = "process")]
pub mod adapter;
