//! Every scene in examples/ is valid, and the reference scene documents every default.

use granular::scene::LoadedScene;
use std::path::Path;

fn examples() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// The granular scenes of examples/ (the fluid-only scenes are checked by the fluid crate).
const GRANULAR_SCENES: [&str; 3] = ["reference.toml", "dry_column.toml", "dry_default.toml"];

#[test]
fn every_granular_example_scene_validates() {
    for name in GRANULAR_SCENES {
        LoadedScene::load(&examples().join(name)).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn reference_scene_states_the_defaults() {
    // Resolving the reference scene must give the same values as resolving a scene that omits
    // every optional key: the reference file documents exactly the defaults of the code.
    let reference = LoadedScene::load(&examples().join("reference.toml")).unwrap().scene;
    let minimal = r#"
name = "reference"
[materials]
grain_density = 1840.0
grain_grain_friction = 0.9
grain_wall_friction = 0.3
[box]
width = 0.8
height = 0.3
[column]
width = 0.1
aspect_ratio = 2.0
disk_diameter = 2.15e-3
polydispersity = 0.1
grains = [{ disks = 3, fraction = 0.79 }, { disks = 4, fraction = 0.21 }]
seed = 1
"#;
    let defaults = LoadedScene::from_text(minimal, "minimal").unwrap().scene;
    assert_eq!(reference, defaults);
}
