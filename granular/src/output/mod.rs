//! What a run writes: VTK series for ParaView, the run summary and settled packings.

pub mod packing;
pub mod summary;
pub mod vtk;

use std::path::Path;

/// Writes `bytes` to `path` through a temporary file renamed into place, so that a reader (or a
/// run that dies) never sees a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}
