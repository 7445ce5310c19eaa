//! The external fluid solver of `examples/external_fluid` (Python, the `iceoryx2` 0.10.0 binding
//! from PyPI, written from docs/protocol.md alone) in coupled runs: a settling disk reaches the
//! terminal velocity of the Di Felice law, and every way the solver can break the protocol on
//! purpose (`--misbehave`) gives a clear coupler error within a second, valid files and no process
//! left behind.
//!
//! Needs `python3` with `iceoryx2==0.10.0` and numpy: the tests fail (they never skip) without
//! them. Install them with `python3 -m pip install iceoryx2==0.10.0 numpy`.

use fluid::coupling::drag::{DragExponent, DragLaw};
use integration::{binary, replace_once, run_command, RunOutput, TempDir};
use schemas::protocol::{Command, Role, Status, COMMAND_ABORT, COMMAND_START, COMMAND_STEP, PHASE_FINAL, STATUS_READY};
use schemas::record::{Log, Message};
use schemas::session::alive;
use schemas::transport::nodes_of_run;
use std::path::{Path, PathBuf};
use std::process::Command as Process;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

const PIP: &str = "python3 -m pip install iceoryx2==0.10.0 numpy";

fn example_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/external_fluid")
}

/// Fails the test, with the command that installs them, unless `python3` has iceoryx2 0.10.0
/// (the version of the Rust crate: another binding version need not be compatible) and numpy.
fn require_python() {
    let check = "import iceoryx2, numpy, importlib.metadata as m; print(m.version('iceoryx2'))";
    let out = Process::new("python3").args(["-c", check]).output().unwrap_or_else(|e| panic!("cannot run python3 ({e}): the external fluid solver needs Python 3.11+ with `{PIP}`"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "`python3 -c \"import iceoryx2, numpy\"` failed: run `{PIP}` first\n{stderr}");
    let version = String::from_utf8_lossy(&out.stdout).trim().to_string();
    assert_eq!(version, "0.10.0", "python3 has iceoryx2 {version}, the protocol needs 0.10.0: run `{PIP}`");
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as u64
}

fn coupler_run(scene: &Path, out: &Path) -> RunOutput {
    run_command(&binary("coupler"), [Path::new("run"), scene, Path::new("--out"), out, Path::new("--quiet")], None)
}

/// The example scene copied into `dir` with the solver given by absolute path and `args`, the
/// packing by absolute path, and `edits` (`(from, to)`, each occurring once) applied.
fn scene_with(dir: &TempDir, args: &[&str], edits: &[(&str, &str)]) -> PathBuf {
    let example = example_dir();
    let mut text = std::fs::read_to_string(example.join("settling.toml")).unwrap();
    let solver = example.join("solver.py").canonicalize().unwrap();
    let command: Vec<String> = std::iter::once(solver.display().to_string()).chain(args.iter().map(|a| a.to_string())).map(|a| integration::toml_string(&a)).collect();
    text = replace_once(&text, r#"fluid_command = ["./solver.py"]"#, &format!("fluid_command = [{}]", command.join(", ")));
    let packing = example.join("../settling_disk_packing.json").canonicalize().unwrap();
    text = replace_once(&text, r#"file = "../settling_disk_packing.json""#, &format!("file = {}", integration::toml_string(&packing.display().to_string())));
    for (from, to) in edits {
        text = replace_once(&text, from, to);
    }
    dir.write("scene.toml", &text)
}

/// The Di Felice law of the workspace's fluid (docs/protocol.md §7), which the Python solver
/// reimplements.
fn law(rho: f64, eta: f64) -> DragLaw {
    DragLaw { rho, eta, exponent: DragExponent::DiFelice }
}

/// γ(Δu) at porosity φ and diameter d.
fn gamma(rho: f64, eta: f64, d: f64, phi: f64, slip: f64) -> f64 {
    law(rho, eta).gamma(slip, phi, d)
}

/// The root of γ(u) u = `weight` (the law's bisection, to 1e-12 relative).
fn terminal_slip(rho: f64, eta: f64, d: f64, phi: f64, weight: f64) -> f64 {
    law(rho, eta).terminal_slip(weight, phi, d)
}

/// What the solver read: ρ_f, η and gravity from the fluid scene the coupler wrote.
fn fluid_properties(out: &Path) -> (f64, f64, [f64; 2]) {
    let scene: toml::Table = toml::from_str(&std::fs::read_to_string(out.join("fluid/scene.toml")).unwrap()).unwrap();
    let fluid = scene["fluid"].as_table().unwrap();
    let g = scene["gravity"].as_array().unwrap();
    (fluid["density"].as_float().unwrap(), fluid["viscosity"].as_float().unwrap(), [g[0].as_float().unwrap(), g[1].as_float().unwrap()])
}

/// (time, vertical velocity) of the disk in every final particle state of the log, and the disk.
fn trajectory(log: &Log) -> (Vec<(f64, f64, f64)>, schemas::protocol::DiskState) {
    let mut states = Vec::new();
    let mut last = None;
    for m in log.messages() {
        if let Message::Particles(h, disks) = m.unwrap().message {
            if h.phase == PHASE_FINAL {
                assert_eq!(disks.len(), 1);
                states.push((h.time, disks[0].velocity[0], disks[0].velocity[1]));
                last = Some(disks[0]);
            }
        }
    }
    (states, last.expect("final particle states in the log"))
}

#[test]
fn a_disk_settles_at_the_terminal_velocity_of_the_drag_law_with_the_python_fluid() {
    // The example scene as it is (relative `./solver.py` resolved against its folder): one disk,
    // 0.7 s, predictor–corrector on, quiescent fluid at porosity 1.
    require_python();
    let dir = TempDir::new("external-settling");
    let out = dir.join("out");
    coupler_run(&example_dir().join("settling.toml"), &out).assert_success().assert_no_panic();
    let log = Log::open(&out.join("exchange.mcap")).unwrap();
    let (states, disk) = trajectory(&log);
    assert_eq!(states.len(), 701, "the initial state and 700 steps");
    let (rho, eta, g) = fluid_properties(&out);
    let (m, volume, d) = (1.0 / disk.inverse_mass, disk.volume, 2.0 * disk.radius);
    let weight = (m - rho * volume) * -g[1];
    // Analytic terminal slip at φ = 1 (φ^(−β) = 1): ½ ρ d (0.63 w + 4.8/s)² w² = W with w = √u,
    // s = √(ρ d/η), so 0.63 w² + (4.8/s) w − √(2W/(ρ d)) = 0.
    let s = (rho * d / eta).sqrt();
    let w = (-4.8 / s + ((4.8 / s).powi(2) + 4.0 * 0.63 * (2.0 * weight / (rho * d)).sqrt()).sqrt()) / (2.0 * 0.63);
    let u_t = w * w;
    assert!((terminal_slip(rho, eta, d, 1.0, weight) / u_t - 1.0).abs() < 1e-12, "the closed form is the law's root");
    // Tolerance: the implicit (Patankar) drag's steady state is exactly γ(u) u = W (protocol §7),
    // so the only error left is the transient. Along the fall the speed grows monotonically; past
    // u₁ = |v(t₁)|, e = u_t − u obeys e⁺ ≤ e / (1 + Δt γ(u₁)/m) per step (γ increases with the
    // slip, F(u_t) − F(u) ≥ γ(u) e), so at the end e ≤ e(t₁) (1 + Δt γ(u₁)/m)^(−steps since t₁).
    // From t₁ = 0.1 s that bound is ~4e-8 u_t here; we require it to be below 1e-6 (the check
    // stays strict) and the measured error to be below it. (F grows like u^1.7, faster than the
    // bound's γ(u₁) e, so the measured error is far smaller: ~2e-12.)
    let dt = 1e-3;
    let k1 = states.iter().position(|s| s.0 >= 0.1 - 1e-9).unwrap();
    assert!(states.windows(2).all(|p| p[1].2 <= p[0].2), "the fall speed grows monotonically");
    let u1 = -states[k1].2;
    let bound = (u_t - u1) / u_t * (1.0 + dt * gamma(rho, eta, d, 1.0, u1) / m).powf(-((states.len() - 1 - k1) as f64));
    assert!(bound < 1e-6, "the tolerance {bound:e} is too loose to be a check");
    let (t_end, vx, vy) = *states.last().unwrap();
    let error = (-vy - u_t) / u_t;
    eprintln!("terminal velocity at t = {t_end:.3} s: {:.15} m/s, analytic {u_t:.15} m/s, relative {error:.2e} (tolerance {bound:.1e})", -vy);
    assert!(error.abs() <= bound, "v = {vy} m/s, u_t = {u_t} m/s: relative error {error:e} > {bound:e}");
    assert!(vx.abs() < 1e-12 * u_t, "no sideways drift: {vx}");
    // The first step: the disk starts at rest, where γ is small: u(Δt) ≈ (1 − ρ_f V/m) g Δt.
    let a0 = (1.0 - rho * volume / m) * g[1];
    assert!((states[1].2 / (a0 * dt) - 1.0).abs() < 0.01, "first step {} m/s, expected ≈ {} m/s", states[1].2, a0 * dt);
    // The last final forces balance the submerged weight: drag + pressure = −m g.
    let (forces, count) = log.messages().filter_map(|m| match m.unwrap().message {
        Message::Forces(h, f) if h.phase == PHASE_FINAL => Some((f, h.count)),
        _ => None,
    }).last().unwrap();
    assert_eq!(count, 1);
    let total = forces[0].drag[1] + forces[0].pressure[1];
    assert!((total / (-m * g[1]) - 1.0).abs() < 1e-9, "fluid force {total} N/m, weight {} N/m", -m * g[1]);
    assert!((forces[0].pressure[1] / (rho * volume * -g[1]) - 1.0).abs() < 1e-14, "buoyancy −V ρ_f g");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "max_time", "{summary}");
    assert_eq!(summary["fluid"]["status"], "finished", "the solver's summary.json is merged: {summary}");
    assert_eq!(summary["fluid"]["steps"], 700);
    assert_eq!(summary["fluid"]["predictor_corrector"], true);
    assert!(nodes_of_run(&log.metadata().run).is_empty());
}

#[test]
fn a_porous_uniform_flow_moves_the_terminal_velocity_by_the_flow() {
    // `--porosity 0.8 --flow 0 0.05`, without the predictor–corrector: the disk's velocity tends
    // to u_f − u_slip(φ = 0.8), u_slip the law's terminal slip with φ^(−β(φ Re)). Same transient
    // argument as above, with a larger γ: the error is round-off long before the end.
    require_python();
    let dir = TempDir::new("external-porous");
    let scene = scene_with(&dir, &["--porosity", "0.8", "--flow", "0", "0.05"], &[("predictor_corrector = true", "predictor_corrector = false")]);
    let out = dir.join("out");
    coupler_run(&scene, &out).assert_success().assert_no_panic();
    let log = Log::open(&out.join("exchange.mcap")).unwrap();
    let (states, disk) = trajectory(&log);
    let (rho, eta, g) = fluid_properties(&out);
    let m = 1.0 / disk.inverse_mass;
    let slip = terminal_slip(rho, eta, 2.0 * disk.radius, 0.8, (m - rho * disk.volume) * -g[1]);
    let expected = 0.05 - slip;
    let vy = states.last().unwrap().2;
    eprintln!("porosity 0.8, upward flow 0.05 m/s: v = {vy:.15} m/s, expected {expected:.15} m/s (slip {slip:.6} m/s)");
    assert!((vy / expected - 1.0).abs() < 1e-6, "v = {vy}, expected {expected}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["fluid"]["predictor_corrector"], false);
    assert_eq!(summary["fluid"]["porosity"], 0.8);
}

/// Runs the example with `--misbehave kind` (at step 2) and checks the coupler's answer: a
/// non-zero exit whose stderr names the fluid solver, the step and `detail`; an ABORT sent within
/// `detect` of the fault and an exit within one second of it (`exit_within` for `silent`, whose
/// solver ignores the ABORT and is killed after the coupler's 0.5 s grace); a log that opens, a
/// summary that says failed; no solver process and no iceoryx2 node of the run left.
///
/// The fault's time is taken from the log: the coupler's last command before it (STEP 2 for the
/// step faults, START for `silent`) or the READY for `wrong-version`. The reaction measured from
/// the command includes the solver's own work before the fault (a millisecond).
fn misbehave(kind: &str, edits: &[(&str, &str)], step: u64, detail: &str, detect: Duration, exit_within: Duration) {
    require_python();
    let dir = TempDir::new(&format!("external-{kind}"));
    let scene = scene_with(&dir, &["--misbehave", kind, "--misbehave-step", "2"], edits);
    let out = dir.join("out");
    let run = coupler_run(&scene, &out);
    let exited = now_ns();
    run.assert_failure();
    let error = run.stderr.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("no error line:\n{}", run.stderr));
    assert!(error.contains("the fluid solver") && error.contains(&format!("at step {step}")) && error.contains(detail), "{kind}: `{error}` should name the fluid solver, step {step} and `{detail}`");
    let log = Log::open(&out.join("exchange.mcap")).unwrap_or_else(|e| panic!("{kind}: the log of the failed run does not open: {e}"));
    let mut commands: Vec<(u64, Command)> = Vec::new();
    let mut ready: Vec<(u64, Status)> = Vec::new();
    for m in log.messages() {
        let m = m.unwrap();
        match m.message {
            Message::Command(c) => commands.push((m.log_time, c)),
            Message::Status(s) if s.kind == STATUS_READY => ready.push((m.log_time, s)),
            _ => {}
        }
    }
    let (abort_at, abort) = *commands.last().unwrap();
    assert_eq!(abort.kind, COMMAND_ABORT, "{kind}: the last command is ABORT");
    assert_eq!(abort.step, step);
    let fault_at = match kind {
        "wrong-version" => ready.iter().find(|(_, s)| s.role == Role::Fluid as u32).expect("the fluid READY is logged").0,
        "silent" => commands.iter().find(|(_, c)| c.kind == COMMAND_START).unwrap().0,
        _ => commands.iter().find(|(_, c)| c.kind == COMMAND_STEP && c.step == step).unwrap_or_else(|| panic!("{kind}: STEP {step} is logged")).0,
    };
    let (detected, stopped) = (Duration::from_nanos(abort_at - fault_at), Duration::from_nanos(exited - fault_at));
    eprintln!("{kind}: `{error}`: ABORT {:.0} ms after the fault, coupler exit after {:.0} ms", detected.as_secs_f64() * 1e3, stopped.as_secs_f64() * 1e3);
    assert!(detected < detect, "{kind}: ABORT {detected:?} after the fault (limit {detect:?})");
    assert!(stopped < exit_within, "{kind}: the coupler exited {stopped:?} after the fault (limit {exit_within:?})");
    for (_, s) in &ready {
        assert!(!alive(s.pid), "{kind}: the {} solver (pid {}) still runs", if s.role == Role::Fluid as u32 { "fluid" } else { "granular" }, s.pid);
    }
    assert!(ready.iter().any(|(_, s)| s.role == Role::Fluid as u32), "{kind}: the fluid's READY is logged");
    assert!(nodes_of_run(&log.metadata().run).is_empty(), "{kind}: nodes left: {:?}", nodes_of_run(&log.metadata().run));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let status = summary["status"].as_str().unwrap();
    assert!(status.starts_with("failed: the fluid solver") && status.contains(detail), "{kind}: summary status `{status}`");
}

const SECOND: Duration = Duration::from_secs(1);

#[test]
fn every_protocol_break_is_refused_within_a_second() {
    // (kind, scene edits, step of the ABORT, what the error names)
    type Edits<'a> = &'a [(&'a str, &'a str)];
    let without_predictor: Edits = &[("predictor_corrector = true", "predictor_corrector = false")];
    let breaks: [(&str, Edits, u64, &str); 7] = [
        ("wrong-size", &[], 2, "broke the protocol at step 2: forces with count 1 and 2 elements, expected 1"),
        ("wrong-count", &[], 2, "broke the protocol at step 2: forces with count 2 and 1 elements, expected 1"),
        ("nan", &[], 2, "broke the protocol at step 2: the force on disk 0 is not finite"),
        ("wrong-step", &[], 2, "broke the protocol at step 2: forces of step 3"),
        // The final forces of the wrong step, without the predictor–corrector.
        ("wrong-step", without_predictor, 2, "broke the protocol at step 2: forces of step 3"),
        ("wrong-version", &[], 0, "broke the protocol at step 0: it speaks protocol version 999, the coupler 1"),
        // A fluid solver exiting mid-run.
        ("exit", &[], 2, "exited (exit code 3) at step 2"),
    ];
    for (kind, edits, step, detail) in breaks {
        misbehave(kind, edits, step, detail, SECOND, SECOND);
    }
}

#[test]
fn a_silent_fluid_solver_is_reported_within_a_second_of_its_last_sign_of_life() {
    // Its last heartbeat is at most at START: the coupler's 0.9 s silence limit, checked at least
    // every 100 ms, gives the ABORT within ~1 s; the solver ignores it and is killed after the
    // 0.5 s ABORT grace.
    misbehave("silent", &[], 0, "stopped answering (nothing for ", Duration::from_millis(1200), Duration::from_millis(1900));
}
