//! Helpers shared by the fluid crate's integration tests.

use std::path::{Path, PathBuf};

/// A small valid scene: the Poiseuille channel on 16 × 8 cells, steady.
pub const BASE: &str = r#"
[fluid]
density = 1.0
viscosity = 0.1

[mesh]
rectangle = { width = 2.0, height = 1.0, nx = 16, ny = 8 }

[[boundary]]
name = "Bottom"
type = "no_slip"

[[boundary]]
name = "Top"
type = "no_slip"

[[boundary]]
name = "Left"
type = "parabolic"
max_velocity = 1.0

[[boundary]]
name = "Right"
type = "open"

[time]
steady = true
"#;

/// Folder `group/test` under cargo's temporary directory, emptied.
pub fn scratch(group: &str, test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(group).join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
