//! Grainflow's granular solver: non-smooth contact dynamics (Moreau–Jean) of rigid 2D grains
//! made of disks, with a queue-driven Gauss–Seidel contact solver.
//!
//! Folders follow the concepts: [`geometry`] (shapes, mass properties, gaps), [`dynamics`]
//! (body state, local and global contact solves), [`pipeline`] (broad phase and time step),
//! [`scene`] (scene files and column preparation), [`measure`] (mobility, orientations),
//! [`output`] (VTK, summaries, packings) and [`run`] (a whole run with its progress bar).

#[cfg(feature = "process")]
pub mod adapter;
pub mod coupling;
pub mod dynamics;
pub mod geometry;
pub mod pipeline;
pub mod measure;
pub mod output;
pub mod participant;
pub mod run;
pub mod scene;
