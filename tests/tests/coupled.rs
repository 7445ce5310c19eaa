//! Coupled runs through the three processes (`coupler run` launching `granular` and `fluid`):
//! the same states as the solvers linked in one process, a killed solver detected within a
//! second with every file valid and nothing left behind, and two runs at once.

use integration::{binary, examples, run_command, run_command_within, settling_scene, TempDir, RUN_TIME_LIMIT};
use schemas::protocol::{DiskState, PHASE_FINAL};
use schemas::record::{Log, Message};
use schemas::session::alive;
use schemas::transport::nodes_of_run;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};


fn coupler_run(scene: &Path, out: &Path) -> integration::RunOutput {
    run_command(&binary("coupler"), [Path::new("run"), scene, Path::new("--out"), out, Path::new("--quiet")], None)
}

/// The final particle states of every step in a log, in order.
fn final_states(log: &Path) -> Vec<Vec<DiskState>> {
    let log = Log::open(log).unwrap();
    log.messages()
        .filter_map(|m| match m.unwrap().message {
            Message::Particles(h, disks) if h.phase == PHASE_FINAL => Some(disks),
            _ => None,
        })
        .collect()
}

#[test]
fn three_processes_give_the_in_process_states_bit_for_bit() {
    // The same scene and step order, and deterministic solvers: every published state equals
    // the one computed with the solvers linked directly (f64 bits, not a tolerance).
    let dir = TempDir::new("coupled-identical");
    let scene = settling_scene(&dir, 0.1);
    coupler_run(&scene, &dir.join("out")).assert_success().assert_no_panic();
    let recorded = final_states(&dir.join("out/exchange.mcap"));
    let loaded = coupler::scene::CoupledScene::load(&scene).unwrap();
    let mut direct = Vec::new();
    coupler::inprocess::run_in_process(&loaded, &dir.join("direct"), |c| direct.push(c.disks().to_vec())).unwrap();
    assert_eq!(recorded.len(), direct.len() + 1, "steps + the initial state");
    for (step, (a, b)) in recorded[1..].iter().zip(&direct).enumerate() {
        assert_eq!(schemas::protocol::bytes_of(a), schemas::protocol::bytes_of(b), "step {}", step + 1);
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "max_time");
    assert!(summary["fluid"]["steps"].as_u64().unwrap() >= 100);
    for file in ["vtk/particles.pvd", "vtk/fluid.pvd", "granular/summary.json", "fluid/summary.json", "scene.toml"] {
        assert!(dir.join("out").join(file).is_file(), "missing {file}");
    }
    // Both series are written at the same steps and label them with the same times, bit for bit.
    let times = |pvd: &str| -> Vec<String> {
        let text = std::fs::read_to_string(dir.join("out/vtk").join(pvd)).unwrap();
        text.split("timestep=\"").skip(1).map(|t| t.split('"').next().unwrap().to_string()).collect()
    };
    let (particles, fluid) = (times("particles.pvd"), times("fluid.pvd"));
    assert!(particles.len() >= 10, "{particles:?}");
    assert_eq!(particles, fluid);
}

#[test]
fn an_immersed_column_gives_the_in_process_states_bit_for_bit() {
    // The same check on the first 60 steps of the 5 cm column of coupled_reference.toml (over 300
    // disks, asserted) under water with the
    // predictor–corrector: many contacts, the prediction's forces warm-starting the final
    // advance, the fluid's kept Jacobian carried from step to step, all of it in the processes'
    // state exactly as in the linked solvers'.
    let dir = TempDir::new("coupled-identical-column");
    let text = std::fs::read_to_string(examples().join("coupled_reference.toml")).unwrap();
    assert!(text.contains("max_time = 2.0") && text.contains("predictor_corrector = true"));
    let scene = dir.join("column.toml");
    std::fs::write(&scene, text.replace("max_time = 2.0", "max_time = 0.06\nmin_time = 0.06")).unwrap();
    coupler_run(&scene, &dir.join("out")).assert_success().assert_no_panic();
    let recorded = final_states(&dir.join("out/exchange.mcap"));
    let loaded = coupler::scene::CoupledScene::load(&scene).unwrap();
    let mut direct = Vec::new();
    coupler::inprocess::run_in_process(&loaded, &dir.join("direct"), |c| direct.push(c.disks().to_vec())).unwrap();
    assert_eq!((recorded.len(), direct.len()), (61, 60), "steps + the initial state");
    assert!(direct[0].len() > 300, "{} disks", direct[0].len());
    for (step, (a, b)) in recorded[1..].iter().zip(&direct).enumerate() {
        assert_eq!(schemas::protocol::bytes_of(a), schemas::protocol::bytes_of(b), "step {}", step + 1);
    }
    // The critical path: both solvers report busy time, and what is left of the mean step for
    // the hand-overs is positive (busy spans of the two solvers never overlap in lock-step, so
    // a negative transport would mean time counted twice) and less than the step.
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap();
    let path = &summary["critical_path_ms_per_step"];
    let part = |k: &str| path[k].as_f64().unwrap_or_else(|| panic!("critical_path_ms_per_step.{k} in {path}"));
    let step = summary["wall_seconds"]["mean_step_ms"].as_f64().unwrap();
    assert!(part("fluid") > 0.0 && part("granular") > 0.0 && part("coupler") >= 0.0, "{path}");
    assert!(part("transport") > 0.0 && part("transport") < step, "{path}, step {step} ms");
}

/// The pids of `parent`'s children.
fn children(parent: u32) -> Vec<u32> {
    let text = std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children")).unwrap_or_default();
    text.split_whitespace().filter_map(|p| p.parse().ok()).collect()
}

fn command_name(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default().trim().to_string()
}

/// What a test does to a running coupled run.
enum Fault {
    /// SIGKILL to the named solver.
    Kill(&'static str),
    /// SIGINT to the coupler's process group, as Ctrl-C in a terminal does.
    Interrupt,
}

/// Applies `fault` to a running settling disk and checks the coupler's answer: a non-zero exit
/// within one second saying what happened, no process left, no node of the run left in shared
/// memory, and a log that opens with the steps before the fault.
fn fault_and_check(fault: Fault) {
    let victim = match fault {
        Fault::Kill(name) => name,
        Fault::Interrupt => "interrupt",
    };
    let dir = TempDir::new(&format!("coupled-kill-{victim}"));
    let scene = settling_scene(&dir, 20.0);
    let out = dir.join("out");
    let mut coupler = Command::new(binary("coupler"));
    coupler.args([Path::new("run"), &scene, Path::new("--out"), &out, Path::new("--quiet")]).stdout(Stdio::piped()).stderr(Stdio::piped());
    std::os::unix::process::CommandExt::process_group(&mut coupler, 0);
    let mut coupler = coupler.spawn().unwrap();
    let pid = coupler.id();
    // Wait until both solvers run and steps have been recorded.
    let deadline = Instant::now() + Duration::from_secs(30);
    let solvers = loop {
        let kids = children(pid);
        if kids.len() == 2 && std::fs::metadata(out.join("exchange.mcap")).map(|m| m.len() > 50_000).unwrap_or(false) {
            break kids;
        }
        assert!(Instant::now() < deadline, "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    };
    let killed = Instant::now();
    match fault {
        Fault::Kill(name) => signal("-KILL", &solvers.iter().find(|&&p| command_name(p) == name).expect("the victim runs").to_string()),
        Fault::Interrupt => signal("-INT", &format!("-{pid}")),
    }
    let status = loop {
        if let Some(status) = coupler.try_wait().unwrap() {
            break status;
        }
        assert!(killed.elapsed() < Duration::from_secs(10), "the coupler did not stop");
        std::thread::sleep(Duration::from_millis(5));
    };
    let reaction = killed.elapsed();
    let mut stderr = String::new();
    std::io::Read::read_to_string(coupler.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(!status.success() && status.code().is_some(), "{status}: {stderr}");
    assert!(reaction < Duration::from_secs(1), "the coupler took {reaction:?} to stop: {stderr}");
    let said = match fault {
        Fault::Kill(name) => format!("the {name} solver"),
        Fault::Interrupt => "interrupted".to_string(),
    };
    assert!(stderr.contains(&said) && stderr.contains("at step"), "{stderr}");
    for p in solvers {
        assert!(!alive(p), "solver {p} still runs");
    }
    let log = Log::open(&out.join("exchange.mcap")).expect("the log of an aborted run opens");
    let steps = final_states(&out.join("exchange.mcap")).len();
    assert!(steps > 10, "only {steps} states recorded");
    assert!(nodes_of_run(&log.metadata().run).is_empty(), "nodes left: {:?}", nodes_of_run(&log.metadata().run));
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("failed"), "{summary}");
    eprintln!("{victim}: coupler stopped after {reaction:?}, {steps} states in the log");
}

/// `kill SIGNAL TARGET` (a pid, or -pgid for a process group).
fn signal(signal: &str, target: &str) {
    let status = Command::new("kill").args([signal, "--", target]).status().unwrap();
    assert!(status.success());
}

#[test]
fn a_killed_granular_solver_is_detected_within_a_second() {
    fault_and_check(Fault::Kill("granular"));
}

#[test]
fn a_killed_fluid_solver_is_detected_within_a_second() {
    fault_and_check(Fault::Kill("fluid"));
}

#[test]
fn ctrl_c_stops_all_three_processes_cleanly() {
    fault_and_check(Fault::Interrupt);
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    // Run ids are unique per coupler process: both runs complete and, being the same scene,
    // record the same states bit for bit.
    let dir = TempDir::new("coupled-two");
    let scene = settling_scene(&dir, 0.2);
    let (a, b) = (dir.join("a"), dir.join("b"));
    let (sa, sb) = (scene.clone(), scene.clone());
    let first = std::thread::spawn(move || coupler_run(&sa, &a));
    let second = coupler_run(&sb, &dir.join("b"));
    first.join().unwrap().assert_success();
    second.assert_success();
    let (ra, rb) = (final_states(&dir.join("a/exchange.mcap")), final_states(&b.join("exchange.mcap")));
    assert_eq!(ra.len(), rb.len());
    assert!(ra.iter().zip(&rb).all(|(x, y)| schemas::protocol::bytes_of(x) == schemas::protocol::bytes_of(y)));
}

/// The CPUs in `/proc/PID/status`'s `Cpus_allowed_list` ("0-2,5"); empty once the process is gone.
fn allowed_cpus(pid: u32) -> Vec<usize> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let Some(list) = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")) else { return Vec::new() };
    list.trim()
        .split(',')
        .flat_map(|range| {
            let (lo, hi) = range.split_once('-').unwrap_or((range, range));
            lo.parse::<usize>().unwrap()..=hi.parse::<usize>().unwrap()
        })
        .collect()
}

/// Runs the settling scene with `--placement placement` and returns the CPU sets of the coupler and
/// of each solver seen while they ran (by command name), and the run's summary.
fn placed_run(placement: &str) -> (Vec<usize>, std::collections::BTreeMap<String, Vec<usize>>, serde_json::Value) {
    let dir = TempDir::new(&format!("coupled-placement-{placement}"));
    let (scene, out) = (settling_scene(&dir, 0.3), dir.join("out"));
    let mut coupler = Command::new(binary("coupler")).args([Path::new("run"), &scene, Path::new("--out"), &out, Path::new("--quiet"), Path::new("--placement"), Path::new(placement)]).stdout(Stdio::null()).spawn().unwrap();
    let (mut own, mut solvers) = (Vec::new(), std::collections::BTreeMap::new());
    let deadline = Instant::now() + RUN_TIME_LIMIT;
    while coupler.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the run did not end");
        // The coupler pins itself just after launching the solvers, and unpins after they exit:
        // its set is the one last seen while a solver ran.
        let running = children(coupler.id());
        let coupler_cpus = allowed_cpus(coupler.id());
        for pid in &running {
            let cpus = allowed_cpus(*pid);
            // A child still named `coupler` is between fork and exec: not a solver yet.
            if !cpus.is_empty() && command_name(*pid) != "coupler" {
                solvers.insert(command_name(*pid), cpus);
                own = coupler_cpus.clone();
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(coupler.wait().unwrap().success());
    assert_eq!(solvers.keys().collect::<Vec<_>>(), ["fluid", "granular"], "both solvers seen running");
    (own, solvers, serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap())
}

#[test]
fn the_launched_solvers_share_one_cpu_and_the_coupler_keeps_the_others() {
    // docs/protocol.md §8: with two CPUs or more allowed, both solvers are restricted to the same
    // one, the coupler to all the others, as summary.json reports; `free` restricts nobody.
    let allowed = allowed_cpus(std::process::id());
    let (coupler, solvers, summary) = placed_run("shared");
    if allowed.len() < 2 {
        assert!(summary.get("placement").is_none() && solvers.values().all(|c| *c == allowed), "{summary}");
        return;
    }
    let placement = &summary["placement"];
    let cpu = placement["solvers"].as_u64().unwrap_or_else(|| panic!("placement in {summary}")) as usize;
    let others: Vec<usize> = allowed.iter().copied().filter(|&c| c != cpu).collect();
    assert!(solvers.values().all(|c| *c == [cpu]), "solvers on {solvers:?}, summary {placement}");
    assert_eq!(coupler, others);
    assert_eq!(placement["coupler"], serde_json::json!(others));
    let (coupler, solvers, summary) = placed_run("free");
    assert!(summary.get("placement").is_none(), "{summary}");
    assert!(coupler == allowed && solvers.values().all(|c| *c == allowed), "coupler {coupler:?}, solvers {solvers:?}");
}

#[test]
fn a_dry_scene_starts_no_fluid_process() {
    let dir = TempDir::new("coupled-dry");
    let out = dir.join("out");
    coupler_run(&integration::scene_path("tiny_column.toml"), &out).assert_success();
    let log = Log::open(&out.join("exchange.mcap")).unwrap();
    let topics: std::collections::BTreeSet<String> = log.messages().map(|m| m.unwrap().topic.name().to_string()).collect();
    assert!(topics.contains("particles") && !topics.contains("forces") && !topics.contains("porosity"), "{topics:?}");
    assert!(!out.join("fluid").exists());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["immersed"], false);
    assert!(summary["R_star"].as_f64().is_some());
}

/// Runs `scene` (an example) with `--compare-dry` and checks that it is stable: at rest, every
/// fluid step and granular sub-step converged, the dry comparison in the summary and on stdout.
/// Returns the summary and R* immersed and dry; fails if the run takes longer than `limit`.
fn immersed_and_dry(scene: &str, limit: Duration) -> (serde_json::Value, f64, f64) {
    let dir = TempDir::new(&format!("coupled-{scene}"));
    let out = dir.join("out");
    let run = run_command_within(&binary("coupler"), [Path::new("run"), &examples().join(scene), Path::new("--out"), &out, Path::new("--quiet"), Path::new("--compare-dry")], None, limit);
    run.assert_success().assert_no_panic();
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "rest", "{summary}");
    assert_eq!(summary["fluid"]["unconverged_steps"], 0);
    assert_eq!(summary["coupling"]["unconverged_substeps"], 0);
    let (wet, dry) = (summary["R_star"].as_f64().unwrap(), summary["dry"]["R_star"].as_f64().unwrap());
    assert!(wet > 0.0 && dry > 0.0);
    assert!((summary["dry"]["ratio"].as_f64().unwrap() - wet / dry).abs() < 1e-12);
    assert!(run.stdout.contains("immersed / dry"), "{}", run.stdout);
    eprintln!("{scene}: R* immersed {wet:.3}, dry {dry:.3}");
    (summary, wet, dry)
}

#[test]
fn an_immersed_column_collapses_stably_and_is_compared_with_its_dry_run() {
    // examples/coupled_reference.toml: a 5 cm column at A = 1 under water. Stable: the run ends
    // at rest before its 2 s limit (an unstable coupling ejects grains out of the fluid mesh or
    // never settles), every fluid step converged, no granular sub-step left unconverged; the
    // summary carries the dry run of the same grains and the ratio of the two mobilities. (The
    // study reports lower mobility under water; this single small column is no sweep, so the
    // ratio is reported, not asserted.)
    let (summary, _, _) = immersed_and_dry("coupled_reference.toml", RUN_TIME_LIMIT);
    assert!(summary["simulated_time"].as_f64().unwrap() < 2.0);
}

#[test]
#[ignore = "long validation (about 6 minutes): cargo test --release -p integration --test coupled -- --ignored"]
fn the_study_column_at_aspect_ratio_2_collapses_stably_under_water() {
    // examples/immersed_column.toml: the study's A = 2 column (1,142 grains, 3,657 disks) in its
    // water tank. Stable: at rest before the 5 s limit, every fluid step and granular sub-step
    // converged (before the open surface's backflow stabilisation, this run blew up at t ≈ 0.68 s).
    // Mobility lower under water than in air for the same packing: the study's finding for tall
    // columns. One realisation, deterministic (same seed, same prepared column for both runs);
    // measured R* 2.55 against 3.23, a margin of 21 %.
    // The limit allows for a loaded machine: the run takes about 6 minutes alone on 2 cores.
    let (_, wet, dry) = immersed_and_dry("immersed_column.toml", Duration::from_secs(1800));
    assert!(wet < dry, "R* immersed {wet} is not below dry {dry}");
}
