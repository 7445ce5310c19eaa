//! Rigid-body state and the non-smooth contact dynamics (Moreau–Jean) solve.

mod bodies;
mod contact;
mod local;
mod solver;

pub use bodies::{BodyKind, Bodies, Disks, Segments};
pub use contact::{Contact, ContactKey};
pub use local::{solve_local, LocalProblem};
pub use solver::{solve_contacts, SolveReport, NORMAL_RESIDUAL, RELATIVE_RESIDUAL, REST_RESIDUAL, SolverMethod, SolverSettings};
