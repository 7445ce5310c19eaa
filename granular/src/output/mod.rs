//! What a run writes: VTK series for ParaView, the run summary and settled packings.

pub mod packing;
pub mod summary;
pub mod vtk;

pub use schemas::files::write_atomic;
