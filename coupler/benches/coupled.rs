//! Coupled-step benchmark (`harness = false`): the time of one coupled step split into fluid,
//! porosity and forces, and grains, with the solvers linked in one process (same step order,
//! `coupler::inprocess`), against the same scene run as three processes (`coupler run`, the
//! solvers sharing one CPU), whose difference is the cost of co-simulation; each round then runs
//! the three processes again placed by the kernel (`--placement free`), for what the placement
//! saves. That difference is split from the three-process run's critical path (its
//! `summary.json`): the solvers' busy times above their in-process compute, and the transport
//! between processes (wake-ups, reading messages). Besides the mean step, each kind of run gives
//! its median step (in one process from the stages' timers, in three from the STEP commands'
//! send times in `exchange.mcap`), because the first steps of the immersed run, where the
//! dry-prepared bed first meets the fluid and its contact network re-balances, cost many times a
//! later step and weigh on the mean (figures in docs/performance.md). The kinds of run alternate
//! for [`ROUNDS`] rounds; the figures of each round and their medians go to a JSON report.
//!
//!     cargo build --release --workspace --bins && cargo bench -p coupler --bench coupled
//!     cargo bench -p coupler --bench coupled -- report.json      # another report path
//!     cargo bench -p coupler --bench coupled -- --rounds 5       # more rounds
//!
//! Scene: the study's grains (d = 2.15 mm, 3- and 4-disk rods) in a column of R_i = 7.7 cm at
//! A = 1 (1,054 disks, against the 1,066 of the reference figure) under water, on a 52 × 18
//! rectangle of 1,872 triangles (the size of the reference figure of issue 4), Δt = 1e-3 s with
//! the predictor–corrector, timed over the first `STEPS` coupled steps after the preparation.

use coupler::inprocess::run_in_process;
use coupler::scene::CoupledScene;
use schemas::protocol::{COMMAND_FINISH, COMMAND_STEP};
use schemas::record::{Log, Message};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::Command;

const STEPS: usize = 200;

fn scene_text(max_time: f64) -> String {
    format!(
        r#"name = "bench_coupled"
[coupling]
dt = 1e-3
output_interval = 0.0
[grains.materials]
grain_density = 1840.0
grain_grain_friction = 0.9
grain_wall_friction = 0.3
[grains.box]
width = 0.26
height = 0.18
[grains.column]
width = 0.077
aspect_ratio = 1.0
disk_diameter = 2.15e-3
polydispersity = 0.1
grains = [{{ disks = 3, fraction = 0.79 }}, {{ disks = 4, fraction = 0.21 }}]
seed = 1
[grains.column.preparation]
loose_fraction = 0.35
[grains.time]
max_time = {max_time}
min_time = {max_time}
[flow]
default_boundary = "slip"
[flow.fluid]
density = 1000.0
viscosity = 1e-3
[flow.mesh]
rectangle = {{ width = 0.26, height = 0.18, nx = 52, ny = 18 }}
[[flow.boundary]]
name = "Top"
type = "open"
pressure = 0.0
"#
    )
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// In-process and three-process runs are alternated this many times by default (`--rounds N`):
/// the host's speed drifts by 10-30 % over minutes, more than the overhead being measured, and
/// a single pair of runs gave overheads from -1 % to 33 % for the same build.
const ROUNDS: usize = 3;

/// The in-process run: its per-step figures and the number of steps.
fn in_process(scene: &CoupledScene, scratch: &Path) -> (serde_json::Value, u64) {
    let mut contacts = 0usize;
    // Each step's compute (ms): the growth of the stages' summed wall time over the step.
    let (mut step_ms, mut before) = (Vec::new(), 0.0);
    let (outcome, coupled) = run_in_process(scene, &scratch.join("inprocess"), |c| {
        contacts += c.grains.world.contacts.len();
        let s = c.stages;
        let total = s.fluid + s.coupling + s.grains;
        step_ms.push(1e3 * (total - before));
        before = total;
    })
    .expect("in-process run");
    let g = coupled.grains.world.stats;
    let s = coupled.stages;
    let steps = outcome.steps as f64;
    let fluid = &coupled.fluid.as_ref().expect("immersed").core;
    let figures = json!({
        "disks": coupled.disks().len(),
        "triangles": fluid.fluid.mesh.triangles.len(),
        "total": 1e3 * (s.fluid + s.coupling + s.grains) / steps,
        "median_step": median(&step_ms),
        "fluid": 1e3 * s.fluid / steps,
        "porosity_and_forces": 1e3 * s.coupling / steps,
        "grains": 1e3 * s.grains / steps,
        "fluid_split": {
            "assembly": 1e3 * s.assembly / steps,
            "factorisation": 1e3 * s.factorisation / steps,
            "triangular_solves": 1e3 * s.triangular / steps,
            "newton_iterations_per_solve": s.newton_iterations as f64 / s.fluid_solves as f64,
            "jacobians_per_solve": s.jacobians as f64 / s.fluid_solves as f64,
        },
        "grains_split": {
            "prediction": 1e3 * s.prediction / steps,
            "substeps_per_step": s.substeps as f64 / steps,
            "potential_contacts": contacts as f64 / steps,
            "local_solves_per_contact_and_substep": g.local_solves as f64 / (contacts as f64 / steps) / g.sub_steps as f64,
            "retried_substeps": g.retries,
            "unconverged_substeps": g.unconverged,
        },
    });
    (figures, outcome.steps)
}

/// The three-process run (`coupler run --placement placement`): its summary and its median
/// step (ms).
fn three_processes(text: &str, scratch: &Path, placement: &str) -> (serde_json::Value, f64) {
    let file = scratch.join("bench_coupled.toml");
    std::fs::create_dir_all(scratch).unwrap();
    std::fs::write(&file, text).unwrap();
    let out = scratch.join("processes");
    let _ = std::fs::remove_dir_all(&out);
    let bin = workspace().join("target/release/coupler");
    let status = Command::new(&bin).args(["run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--placement", placement]).status().expect("run the coupler binary (build it with cargo build --release --workspace --bins)");
    assert!(status.success(), "the three-process run failed");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (summary, median(&step_intervals_ms(&out.join("exchange.mcap"))))
}

/// The length of each coupled step of a recorded run (ms): from the coupler's sending of its
/// STEP to the next command (the next STEP or FINISH), as logged.
fn step_intervals_ms(log: &Path) -> Vec<f64> {
    let log = Log::open(log).expect("the run's log reads back");
    let sent: Vec<u64> = log
        .messages()
        .map(|m| m.expect("a valid message"))
        .filter_map(|m| match m.message {
            Message::Command(c) if c.kind == COMMAND_STEP || c.kind == COMMAND_FINISH => Some(m.log_time),
            _ => None,
        })
        .collect();
    sent.windows(2).map(|w| 1e-6 * (w[1] - w[0]) as f64).collect()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 { s[m] } else { 0.5 * (s[m - 1] + s[m]) }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rounds = args.iter().position(|a| a == "--rounds").map(|k| args.get(k + 1).and_then(|v| v.parse().ok()).filter(|&n: &usize| n > 0).expect("--rounds N: a positive integer")).unwrap_or(ROUNDS);
    let report = args.iter().enumerate().find(|(k, a)| !a.starts_with("--") && (*k == 0 || args[k - 1] != "--rounds")).map(|(_, a)| PathBuf::from(a)).unwrap_or_else(|| workspace().join("target/bench/coupled.json"));
    let report = if report.is_relative() { workspace().join(report) } else { report };
    let scratch = std::env::temp_dir().join(format!("grainflow-bench-coupled-{}", std::process::id()));
    let max_time = STEPS as f64 * 1e-3;
    let text = scene_text(max_time);
    let scene = CoupledScene::from_text(&text, "bench_coupled").expect("the bench scene is valid");

    let mut per_round = Vec::new();
    for round in 1..=rounds {
        eprintln!("round {round}/{rounds}: {STEPS} coupled steps in one process, then in three (shared CPU, then free)");
        let (inproc, steps) = in_process(&scene, &scratch);
        // The fluid process also computes the porosity and the forces.
        let inproc_fluid = inproc["fluid"].as_f64().unwrap() + inproc["porosity_and_forces"].as_f64().unwrap();
        let (summary, three_median_ms) = three_processes(&text, &scratch, "shared");
        // The same run with the solvers placed by the kernel: what the shared placement saves.
        let (free, free_median_ms) = three_processes(&text, &scratch, "free");
        let free_ms = free["wall_seconds"]["mean_step_ms"].as_f64().unwrap();
        let three_ms = summary["wall_seconds"]["mean_step_ms"].as_f64().unwrap();
        let steps3 = summary["steps"].as_u64().unwrap() as f64;
        // Each solver's busy time (computing, writing its messages), the coupler's turnaround and
        // the rest, the hand-overs (coupler/src/summary.rs, CriticalPath).
        let path = summary["critical_path_ms_per_step"].clone();
        let in_ms = inproc["total"].as_f64().unwrap();
        let in_median_ms = inproc["median_step"].as_f64().unwrap();
        eprintln!("  one process {in_ms:.2} ms per step, three {three_ms:.2} ms: overhead {:.1} %", 100.0 * (three_ms - in_ms) / in_ms);
        eprintln!("  median step: one process {in_median_ms:.2} ms, three {three_median_ms:.2} ms: overhead {:.1} %", 100.0 * (three_median_ms - in_median_ms) / in_median_ms);
        eprintln!("  three processes placed by the kernel (--placement free): {free_ms:.2} ms per step, median step {free_median_ms:.2} ms: overhead {:.1} %", 100.0 * (free_ms - in_ms) / in_ms);
        per_round.push(json!({
            "steps": steps,
            "in_process_ms_per_step": inproc,
            "three_processes_ms_per_step": three_ms,
            "three_process_steps": steps3,
            "three_processes_split_ms_per_step": {
                "fluid": 1e3 * summary["wall_seconds"]["fluid"].as_f64().unwrap() / steps3,
                "grains": 1e3 * summary["wall_seconds"]["grains"].as_f64().unwrap() / steps3,
            },
            "three_processes_critical_path_ms_per_step": path,
            "three_processes_compute_above_in_process_ms_per_step": {
                "fluid": path["fluid"].as_f64().unwrap_or(f64::NAN) - inproc_fluid,
                "grains": path["granular"].as_f64().unwrap_or(f64::NAN) - inproc["grains"].as_f64().unwrap(),
            },
            "co_simulation_overhead": (three_ms - in_ms) / in_ms,
            "three_processes_median_step_ms": three_median_ms,
            "median_step_overhead": (three_median_ms - in_median_ms) / in_median_ms,
            "overhead_ms_per_step": three_ms - in_ms,
            "transport_ms_per_step": path["transport"],
            "free_placement": {
                "three_processes_ms_per_step": free_ms,
                "three_processes_median_step_ms": free_median_ms,
                "co_simulation_overhead": (free_ms - in_ms) / in_ms,
                "transport_ms_per_step": free["critical_path_ms_per_step"]["transport"],
            },
        }));
    }
    let column = |f: &dyn Fn(&serde_json::Value) -> f64| per_round.iter().map(f).collect::<Vec<f64>>();
    let in_ms = column(&|r| r["in_process_ms_per_step"]["total"].as_f64().unwrap());
    let three_ms = column(&|r| r["three_processes_ms_per_step"].as_f64().unwrap());
    let overheads = column(&|r| r["co_simulation_overhead"].as_f64().unwrap());
    let first = &per_round[0]["in_process_ms_per_step"];
    let figures = json!({
        "scene": { "disks": first["disks"], "triangles": first["triangles"], "dt": 1e-3, "predictor_corrector": true, "steps": per_round[0]["steps"] },
        "rounds": rounds,
        "median": {
            "in_process_ms_per_step": median(&in_ms),
            "three_processes_ms_per_step": median(&three_ms),
            "co_simulation_overhead": median(&overheads),
            "in_process_median_step_ms": median(&column(&|r| r["in_process_ms_per_step"]["median_step"].as_f64().unwrap())),
            "three_processes_median_step_ms": median(&column(&|r| r["three_processes_median_step_ms"].as_f64().unwrap())),
            "median_step_overhead": median(&column(&|r| r["median_step_overhead"].as_f64().unwrap())),
            "transport_ms_per_step": median(&column(&|r| r["transport_ms_per_step"].as_f64().unwrap_or(f64::NAN))),
            "fluid_ms_per_step": median(&column(&|r| r["in_process_ms_per_step"]["fluid"].as_f64().unwrap())),
            "grains_ms_per_step": median(&column(&|r| r["in_process_ms_per_step"]["grains"].as_f64().unwrap())),
            "free_placement_three_processes_ms_per_step": median(&column(&|r| r["free_placement"]["three_processes_ms_per_step"].as_f64().unwrap())),
            "free_placement_co_simulation_overhead": median(&column(&|r| r["free_placement"]["co_simulation_overhead"].as_f64().unwrap())),
        },
        "per_round": per_round,
    });
    eprintln!("{}", serde_json::to_string_pretty(&figures["median"]).unwrap());
    if let Some(dir) = report.parent() {
        std::fs::create_dir_all(dir).unwrap();
    }
    std::fs::write(&report, serde_json::to_string_pretty(&figures).unwrap()).unwrap();
    eprintln!("report written to {}", report.display());
    let _ = std::fs::remove_dir_all(&scratch);
}
