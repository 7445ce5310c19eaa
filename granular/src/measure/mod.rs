//! Measurements of the study (DESIGN.md §6): mobility of the deposit and grain orientations.

mod mobility;
mod orientation;

pub use mobility::{largest_cluster, Mobility};
pub use orientation::{fold_orientation, OrientationHistogram};
