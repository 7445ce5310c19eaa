//! What a fluid run writes: the VTK series for ParaView and the run summary.

pub mod summary;
pub mod vtk;

pub use schemas::files::write_atomic;
