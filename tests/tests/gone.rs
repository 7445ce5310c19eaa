//! How the coupler names a fluid solver that leaves the run: one that exits before its READY is
//! gone "during the handshake" (not "at step 0"), one that exits cleanly (code 0) in the middle
//! of the run without reporting DONE is gone "before DONE at step n".

use integration::{binary, replace_once, run_command, settling_scene, toml_string, TempDir};
use std::path::{Path, PathBuf};

/// The settling-disk scene in `dir` with `fluid_command` as the fluid's command line.
fn scene_with_fluid(dir: &TempDir, command: &[String]) -> PathBuf {
    let scene = settling_scene(dir, 5.0);
    let text = std::fs::read_to_string(&scene).unwrap();
    let line = format!("[coupling]\nfluid_command = [{}]", command.iter().map(|a| toml_string(a)).collect::<Vec<_>>().join(", "));
    dir.write("settling_disk.toml", &replace_once(&text, "[coupling]", &line))
}

/// The coupler's `error: …` line for a run of `scene`, which must fail.
fn error_line(scene: &Path, out: &Path) -> String {
    let run = run_command(&binary("coupler"), [Path::new("run"), scene, Path::new("--out"), out, Path::new("--quiet")], None);
    run.assert_failure();
    run.stderr.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("no error line:\n{}", run.stderr)).to_string()
}

#[test]
fn a_solver_that_exits_before_ready_is_gone_during_the_handshake() {
    let dir = TempDir::new("gone-handshake");
    let scene = scene_with_fluid(&dir, &["sh".into(), "-c".into(), "exit 0".into()]);
    let error = error_line(&scene, &dir.join("out"));
    assert!(error.contains("the fluid solver") && error.contains("exited (exit code 0) during the handshake"), "{error}");
    assert!(!error.contains("at step"), "{error}");
}

#[test]
fn a_solver_that_exits_cleanly_without_done_is_gone_before_done() {
    // The built-in fluid solver under a shell that kills it once the run is under way and then
    // exits 0 itself: the coupler's child ends cleanly, without DONE.
    let dir = TempDir::new("gone-before-done");
    let fluid = binary("fluid").display().to_string();
    // The solver's frame 0 (`vtk/fluid_000000.vtu` under its `--vtk-root`) follows the handshake.
    let script = format!(
        "prev=; for a in \"$@\"; do [ \"$prev\" = --vtk-root ] && root=$a; prev=$a; done; \
         \"{fluid}\" \"$@\" & pid=$!; \
         while [ ! -e \"$root/vtk/fluid_000000.vtu\" ]; do sleep 0.05; done; kill -9 $pid; exit 0"
    );
    let scene = scene_with_fluid(&dir, &["sh".into(), "-c".into(), script, "fluid".into()]);
    let error = error_line(&scene, &dir.join("out"));
    assert!(error.contains("the fluid solver") && error.contains("exited (exit code 0) before DONE at step"), "{error}");
}
