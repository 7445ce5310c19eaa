//! `coupler replay LOG --solver granular|fluid [--check]`: one solver re-run alone against a
//! recorded run reproduces every message it published, bit for bit; a deliberately altered
//! message is named (step, topic, element, field); a log of another protocol version, a
//! truncated log and a corrupted chunk are refused with an error naming the file.

use integration::{binary, settling_scene, run_command, RunOutput, TempDir};
use schemas::protocol::{DiskForce, PHASE_FINAL, PROTOCOL_VERSION};
use schemas::record::{Log, Message, Recorder, RunMetadata};
use std::path::{Path, PathBuf};
use std::time::Instant;


/// `coupler run SCENE --out OUT --quiet`, which must succeed; returns its log.
fn record(scene: &Path, out: &Path) -> PathBuf {
    let run = run_command(&binary("coupler"), [Path::new("run"), scene, Path::new("--out"), out, Path::new("--quiet")], None);
    run.assert_success().assert_no_panic();
    eprintln!("coupler run {} took {:.2} s", scene.display(), run.elapsed.as_secs_f64());
    out.join("exchange.mcap")
}

/// `coupler replay LOG --solver SOLVER [--check] --out OUT`.
fn replay(log: &Path, solver: &str, check: bool, out: &Path) -> RunOutput {
    let mut args = vec![Path::new("replay"), log, Path::new("--solver"), Path::new(solver), Path::new("--out"), out];
    if check {
        args.push(Path::new("--check"));
    }
    let run = run_command(&binary("coupler"), args, None);
    eprintln!("replay --solver {solver}{} of {} took {:.2} s", if check { " --check" } else { "" }, log.display(), run.elapsed.as_secs_f64());
    run
}

/// A successful checked replay: exit 0, and every message the solver published matched.
fn assert_all_matched(run: &RunOutput) -> usize {
    run.assert_success().assert_no_panic();
    let line = run.stdout.lines().find(|l| l.contains("matched the log bit for bit")).unwrap_or_else(|| panic!("no match count:\n{}", run.stdout));
    let numbers: Vec<usize> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert!(numbers.len() >= 2 && numbers[0] == numbers[1] && numbers[0] > 0, "{line}");
    numbers[0]
}

/// A replay refused or failed cleanly: non-zero exit without a panic, stderr naming `needles`.
fn assert_refused(run: &RunOutput, needles: &[&str]) {
    run.assert_failure().assert_stderr_contains(needles);
}

/// Rewrites the log `from` to `to` message by message with the Recorder (one chunk per step, as
/// the coupler writes it), letting `alter` change any message.
fn rewrite(from: &Path, to: &Path, mut alter: impl FnMut(&mut Message)) {
    let log = Log::open(from).unwrap();
    let mut recorder = Recorder::create(to, log.metadata()).unwrap();
    for (name, data) in log.attachments() {
        recorder.attach(name, data).unwrap();
    }
    for logged in log.messages() {
        let logged = logged.unwrap();
        let mut message = logged.message;
        alter(&mut message);
        let t = logged.log_time;
        match &message {
            Message::Command(c) => recorder.record_command(c, t),
            Message::Status(s) => recorder.record_status(s, t),
            Message::Particles(h, disks) => recorder.record_particles(h, disks, t).and_then(|()| if h.phase == PHASE_FINAL { recorder.end_step() } else { Ok(()) }),
            Message::Forces(h, forces) => recorder.record_forces(h, forces, t),
            Message::Porosity(h, phi) => recorder.record_porosity(h, phi, t),
        }
        .unwrap();
    }
    recorder.finish().unwrap();
}

/// `(offset, length)` of every top-level Chunk record (opcode 0x06) of an MCAP file.
fn chunks(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut found = Vec::new();
    let mut at = 8; // the magic
    while at + 9 <= bytes.len() {
        let length = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        match bytes[at] {
            0x06 => found.push((at, 9 + length)),
            0x0f => break, // Data End
            _ => {}
        }
        at += 9 + length;
    }
    found
}

/// Rewrites the log `from` to `to` with `alter` applied to the final forces of step `step`.
fn rewrite_final_forces(from: &Path, to: &Path, step: u64, alter: impl Fn(&mut [DiskForce])) {
    rewrite(from, to, |m| {
        if let Message::Forces(h, forces) = m {
            if h.step == step && h.phase == PHASE_FINAL {
                alter(forces);
            }
        }
    });
}

fn flip_lowest_bit(x: &mut f64) {
    *x = f64::from_bits(x.to_bits() ^ 1);
}

#[test]
fn a_dry_run_replays_bit_for_bit_and_an_altered_particle_is_named() {
    let started = Instant::now();
    let dir = TempDir::new("replay-dry");
    let log = record(&integration::scene_path("tiny_column.toml"), &dir.join("run"));

    let checked = replay(&log, "granular", true, &dir.join("replay"));
    let matched = assert_all_matched(&checked);
    assert!(checked.stdout.contains("particles"), "{}", checked.stdout);
    assert!(dir.join("replay/granular/summary.json").is_file() && dir.join("replay/vtk/particles.pvd").is_file());
    // The replay ran under a new run id and left no iceoryx2 node behind.
    let run_id = checked.stdout.split(" as run ").nth(1).and_then(|r| r.split_whitespace().next()).unwrap();
    assert!(schemas::transport::nodes_of_run(run_id).is_empty(), "{:?}", schemas::transport::nodes_of_run(run_id));

    // A dry run has no fluid to replay.
    assert_refused(&replay(&log, "fluid", true, &dir.join("replay-fluid")), &[log.to_str().unwrap(), "dry", "no fluid solver"]);

    // One bit of one disk's velocity in the final particles of step 3: the first difference.
    let altered = dir.join("altered.mcap");
    rewrite(&log, &altered, |m| {
        if let Message::Particles(h, disks) = m {
            if h.step == 3 && h.phase == PHASE_FINAL {
                flip_lowest_bit(&mut disks[1].velocity[0]);
            }
        }
    });
    let run = replay(&altered, "granular", true, &dir.join("replay-altered"));
    assert_refused(&run, &[altered.to_str().unwrap(), "first difference at step 3, topic particles (final)", "element 1, field velocity[0]", "recorded", "replayed"]);
    assert_eq!(run.status.code(), Some(3), "a mismatch exits with code 3:\n{}", run.stderr);
    eprintln!("{matched} messages matched; dry test took {:.2} s", started.elapsed().as_secs_f64());
}

#[test]
fn an_immersed_run_replays_each_solver_bit_for_bit_and_altered_forces_are_named() {
    // Predictor–corrector (settling_disk.toml): the replays send the recorded messages in
    // causal order (predicted forces → predicted particles → final forces → final particles).
    let started = Instant::now();
    let dir = TempDir::new("replay-immersed");
    let log = record(&settling_scene(&dir, 0.05), &dir.join("run"));

    // The log is self-contained: the scene's packing file is stored in it, so the replays
    // run with the original file gone.
    let packing = Log::open(&log).unwrap().attachments().iter().find(|(key, _)| key == "grains.packing.file").map(|(_, data)| data.clone());
    assert_eq!(packing.as_deref(), Some(std::fs::read(dir.join("settling_disk_packing.json")).unwrap().as_slice()));
    std::fs::remove_file(dir.join("settling_disk_packing.json")).unwrap();
    let granular = assert_all_matched(&replay(&log, "granular", true, &dir.join("granular")));
    let fluid_run = replay(&log, "fluid", true, &dir.join("fluid"));
    let fluid = assert_all_matched(&fluid_run);
    assert!(fluid_run.stdout.contains("forces") && fluid_run.stdout.contains("porosity"), "{}", fluid_run.stdout);
    assert!(dir.join("fluid/fluid/summary.json").is_file() && dir.join("fluid/vtk/fluid.pvd").is_file());

    // An output of the fluid altered: the fluid's replay names it.
    let altered = dir.join("altered-output.mcap");
    rewrite_final_forces(&log, &altered, 5, |forces| flip_lowest_bit(&mut forces[0].pressure[1]));
    let run = replay(&altered, "fluid", true, &dir.join("fluid-altered"));
    assert_refused(&run, &["first difference at step 5, topic forces (final)", "element 0, field pressure[1]"]);
    assert_eq!(run.status.code(), Some(3));

    // An input of the grains altered (the final forces of step 5): the granular solver's
    // answer, its final particles of step 6, is the first message to differ, first in its
    // header (the kinetic energy precedes the disks in the payload).
    rewrite_final_forces(&log, &altered, 5, |forces| forces[0].drag[1] *= 1.001);
    let run = replay(&altered, "granular", true, &dir.join("granular-altered"));
    assert_refused(&run, &["first difference at step 6, topic particles (final)", "header, field kinetic_energy"]);
    eprintln!("{granular} granular and {fluid} fluid messages matched; immersed test took {:.2} s", started.elapsed().as_secs_f64());
}

#[test]
fn a_log_of_another_protocol_version_is_refused() {
    let dir = TempDir::new("replay-version");
    let file = dir.join("v999.mcap");
    let metadata = RunMetadata { protocol_version: 999, ..RunMetadata::new(integration::tiny_column_text(), "1-0") };
    Recorder::create(&file, &metadata).unwrap().finish().unwrap();
    let run = replay(&file, "granular", true, &dir.join("replay"));
    assert_refused(&run, &[file.to_str().unwrap(), "protocol version 999", &format!("version {PROTOCOL_VERSION}")]);
}

#[test]
fn a_truncated_log_is_refused_for_a_check_and_its_complete_steps_replay_without_one() {
    let dir = TempDir::new("replay-truncated");
    let log = record(&integration::scene_path("tiny_column.toml"), &dir.join("run"));
    let bytes = std::fs::read(&log).unwrap();
    let chunks = chunks(&bytes);
    assert!(chunks.len() > 10, "{} chunks", chunks.len());
    // Cut in the middle of a chunk, as a killed coupler leaves its file.
    let (at, length) = chunks[chunks.len() / 2];
    let cut = dir.join("truncated.mcap");
    std::fs::write(&cut, &bytes[..at + length / 2]).unwrap();
    assert!(Log::open(&cut).unwrap().truncated());

    assert_refused(&replay(&cut, "granular", true, &dir.join("checked")), &[cut.to_str().unwrap(), "truncated log", "--check needs a complete log"]);

    let run = replay(&cut, "granular", false, &dir.join("unchecked"));
    run.assert_success().assert_no_panic();
    assert!(run.stdout.contains("the log is truncated") && run.stdout.contains("not checked"), "{}", run.stdout);
    assert!(dir.join("unchecked/granular/summary.json").is_file());
}

#[test]
fn a_log_with_a_corrupted_chunk_is_refused() {
    let dir = TempDir::new("replay-corrupt");
    let log = record(&integration::scene_path("tiny_column.toml"), &dir.join("run"));
    let mut bytes = std::fs::read(&log).unwrap();
    let chunks = chunks(&bytes);
    let (at, length) = chunks[chunks.len() / 2];
    bytes[at + length / 2] ^= 0xff;
    let bad = dir.join("corrupt.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    for (solver, check) in [("granular", true), ("granular", false)] {
        assert_refused(&replay(&bad, solver, check, &dir.join("replay")), &[bad.to_str().unwrap(), &format!("corrupt chunk at byte {at}")]);
    }
}
