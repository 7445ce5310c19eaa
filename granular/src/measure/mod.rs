//! Measurements of the study (docs/design.md §7): mobility of the deposit and grain orientations.

mod mobility;
mod orientation;

pub use mobility::{largest_cluster, Mobility};
pub use orientation::{fold_orientation, OrientationHistogram};
