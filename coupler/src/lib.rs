//! The coupler: reads a coupled scene, launches the solvers it needs as child processes, drives
//! the lock-step time loop over iceoryx2 (`schemas::transport`) and records every exchange to
//! MCAP (`schemas::record`). docs/design.md §5, docs/protocol.md.

pub mod scene;
pub mod drive;
pub mod placement;
pub mod process;
pub mod progress;
pub mod summary;
pub mod inprocess;
pub mod replay;
