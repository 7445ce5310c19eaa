//! `coupler run` on a dry scene delegates to the granular solver and writes the run's outputs.

use std::path::PathBuf;
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grainflow-coupler-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const TINY: &str = r#"
[materials]
grain_density = 1840.0
grain_grain_friction = 0.9
grain_wall_friction = 0.3
[box]
width = 0.1
height = 0.05
[column]
width = 0.02
aspect_ratio = 1.0
disk_diameter = 2.15e-3
grains = [{ disks = 3, fraction = 1.0 }]
seed = 3
[column.preparation]
max_settle_time = 0.3
[time]
max_time = 0.3
"#;

#[test]
fn coupler_runs_a_dry_scene() {
    let dir = scratch("dry");
    let scene = dir.join("tiny.toml");
    std::fs::write(&scene, TINY).unwrap();
    let out = dir.join("out");
    let status = Command::new(env!("CARGO_BIN_EXE_coupler")).args(["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]).status().unwrap();
    assert!(status.success());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["scene"], "tiny");
    assert!(summary["R_star"].as_f64().unwrap().is_finite());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn coupler_reports_a_bad_scene_and_exits_non_zero() {
    let dir = scratch("bad");
    let scene = dir.join("bad.toml");
    std::fs::write(&scene, TINY.replace("grain_density = 1840.0", "grain_density = -1.0")).unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_coupler")).args(["run", scene.to_str().unwrap(), "--quiet"]).output().unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("bad.toml") && stderr.contains("materials.grain_density") && stderr.contains("> 0"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}
