//! Solver benchmark (`harness = false`): contact-solve throughput, step time against the number
//! of disks (square piles to 30k disks, piles 33 rows deep to 100k), and the study's dry columns.
//! Progress goes to stderr; the figures go to a JSON report.
//!
//!     cargo bench -p granular --bench solver                  # everything (columns take minutes)
//!     cargo bench -p granular --bench solver -- --no-columns  # without the study columns
//!     cargo bench -p granular --bench solver -- --quick       # up to 10k disks, no columns
//!     cargo bench -p granular --bench solver -- report.json   # another report path
//!
//! Report path: first non-flag argument, else `GRAINFLOW_BENCH_OUT`, else
//! `target/bench/granular.json`; a relative path is taken from the workspace root (cargo runs
//! benches from the package folder). `GRAINFLOW_BENCH_QUICK=1` is the same as `--quick`.
//!
//! Piles are built cheaply as a triangular lattice of disks of radius R0 = 1.075 mm (±5%
//! deterministic jitter) between a floor and two walls: horizontal spacing 2 r_max + GAP, every
//! disk lowered until it is GAP = 1e-7 m above its highest support (the floor or a disk of the
//! rows below), so no two shapes overlap, every disk touches one support to within GAP and its
//! other supports to within the radius jitter (≤ 0.2 mm). "Clumps" are three consecutive disks
//! of a row joined rigidly (near-collinear 3-disk rods, aspect ratio ≈ 3); "disks" are the same
//! disks as single grains, so both kinds of pile have the same geometry.

use granular::dynamics::{solve_contacts, Bodies, Contact, SolverMethod, SolverSettings, NORMAL_RESIDUAL, RELATIVE_RESIDUAL};
use granular::geometry::Vec2;
use granular::pipeline::{FrictionTable, World, WorldSettings};
use granular::run::{run, RunOptions};
use granular::scene::LoadedScene;
use serde_json::{json, Value};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Mean disk radius (m): d = 2.15 mm as in the study.
const R0: f64 = 1.075e-3;
/// Relative half-width of the deterministic radius jitter.
const JITTER: f64 = 0.05;
/// Gap between a disk and its highest support in the lattice (m).
const GAP: f64 = 1e-7;
const RHO: f64 = 1840.0;
const G: f64 = 9.81;
const GRAIN: u8 = 0;
const WALL: u8 = 1;
/// The study's friction coefficients (grain–grain, grain–wall) and geometric tolerance.
const MU_GRAIN: f64 = 0.9;
const MU_WALL: f64 = 0.3;
const TOLERANCE: f64 = 1e-6;
/// Sub-step of the step-time series: small enough that n_sub = 1 in a settled pile, and about
/// the sub-step of the study's collapses (r_min / 8 at ≈ 0.5 m/s).
const STEP_DT: f64 = 2.5e-4;
/// The scenes' control step (1e-3 s), the sub-step of a pile at rest; solves are much harder.
const CONTROL_DT: f64 = 1e-3;

// ---------------------------------------------------------------------------------------------
// Options, paths, machine info

struct Options {
    out: PathBuf,
    quick: bool,
    columns: bool,
}

fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

fn options() -> Options {
    let mut quick = std::env::var("GRAINFLOW_BENCH_QUICK").map(|v| v == "1" || v.eq_ignore_ascii_case("true")).unwrap_or(false);
    let mut no_columns = false;
    let mut out: Option<PathBuf> = None;
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--quick" => quick = true,
            "--no-columns" => no_columns = true,
            // cargo bench passes --bench to harness = false targets.
            "--bench" => {}
            a if a.starts_with('-') => eprintln!("warning: ignoring unknown option {a}"),
            a => {
                if out.is_none() {
                    out = Some(PathBuf::from(a));
                }
            }
        }
    }
    let out = out
        .or_else(|| std::env::var_os("GRAINFLOW_BENCH_OUT").filter(|v| !v.is_empty()).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("target/bench/granular.json"));
    let out = if out.is_relative() { workspace_root().join(out) } else { out };
    Options { out, quick, columns: !no_columns && !quick }
}

fn command_output(program: &str, args: &[&str]) -> Option<String> {
    let out = Command::new(program).args(args).current_dir(workspace_root()).output().ok()?;
    // Only trailing whitespace is trimmed: `git status --porcelain` lines start with a space.
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim_end().to_string())
}

fn machine() -> Value {
    let nproc = command_output("nproc", &[])
        .and_then(|s| s.parse::<usize>().ok())
        .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()));
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()));
    let status = command_output("git", &["status", "--porcelain", "--untracked-files=no"]);
    let dirty_files: Option<Vec<String>> = status.as_ref().map(|s| s.lines().map(|l| l.get(3..).unwrap_or(l).to_string()).collect());
    json!({
        "nproc": nproc,
        "cpu": cpu,
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
        "rustc": command_output("rustc", &["--version"]),
        "git_commit": command_output("git", &["rev-parse", "HEAD"]),
        "git_dirty": dirty_files.as_ref().map(|f| !f.is_empty()),
        "git_modified_files": dirty_files,
        "profile": if cfg!(debug_assertions) { "debug" } else { "optimized (bench profile)" },
        "threads_used": 1,
    })
}

/// UTC date and time now, ISO 8601.
fn now_utc() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, (rem / 60) % 60, rem % 60)
}

/// Progress line on stderr with the time since the start of the bench.
macro_rules! progress {
    ($start:expr, $($arg:tt)*) => {
        eprintln!("[{:7.1} s] {}", $start.elapsed().as_secs_f64(), format!($($arg)*))
    };
}

fn write_report(path: &Path, report: &Value) {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    }
    let text = serde_json::to_string_pretty(report).expect("the report serialises");
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", tmp.display()));
    std::fs::rename(&tmp, path).unwrap_or_else(|e| panic!("cannot rename to {}: {e}", path.display()));
}

// ---------------------------------------------------------------------------------------------
// Piles

/// Disks of a lattice pile, row-major (`ny` rows of `nx` disks), and its box.
#[derive(Clone)]
struct Pile {
    nx: usize,
    ny: usize,
    centres: Vec<Vec2>,
    radii: Vec<f64>,
    width: f64,
    height: f64,
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A triangular-lattice pile of about `n` disks, roughly square or of `rows` rows (`nx` a
/// multiple of 3 for the clumps): centres at x = x0 + i s (+ s/2 on odd rows), s = 2 r_max + GAP,
/// and each disk as low as it can be while GAP clear of the floor and of every disk of the two
/// rows below.
fn lattice(n: usize, rows: Option<usize>) -> Pile {
    let r_max = R0 * (1.0 + JITTER);
    let s = 2.0 * r_max + GAP;
    let triple = |x: f64| ((x / 3.0).round() as usize).max(1) * 3;
    let (nx, ny) = match rows {
        Some(ny) => (triple(n as f64 / ny as f64), ny),
        None => {
            // Rows are about (√3/2) s apart: nx ≈ 0.866 ny for a square pile.
            let nx = triple((0.866 * n as f64).sqrt());
            (nx, ((n as f64 / nx as f64).round() as usize).max(1))
        }
    };
    let radii: Vec<f64> = (0..nx * ny)
        .map(|k| {
            let u = (splitmix(k as u64) >> 11) as f64 / (1u64 << 53) as f64;
            R0 * (1.0 + JITTER * (2.0 * u - 1.0))
        })
        .collect();
    let x0 = r_max + GAP;
    let mut centres = vec![Vec2::zeros(); nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            let k = j * nx + i;
            let r = radii[k];
            let x = x0 + i as f64 * s + if j % 2 == 1 { 0.5 * s } else { 0.0 };
            let mut y = r + GAP;
            for jj in j.saturating_sub(2)..j {
                for ii in i.saturating_sub(2)..(i + 3).min(nx) {
                    let o = jj * nx + ii;
                    let reach = r + radii[o] + GAP;
                    let dx = x - centres[o].x;
                    if dx.abs() < reach {
                        y = y.max(centres[o].y + (reach * reach - dx * dx).sqrt());
                    }
                }
            }
            centres[k] = Vec2::new(x, y);
        }
    }
    let width = x0 + (nx - 1) as f64 * s + 0.5 * s + r_max + GAP;
    let height = centres.iter().zip(&radii).map(|(c, r)| c.y + r).fold(0.0, f64::max);
    Pile { nx, ny, centres, radii, width, height }
}

/// Smallest gap between the pile's shapes (m), over the pairs within the alert distance.
fn min_gap(w: &World) -> f64 {
    next_problem(w, 1.0).1.iter().map(|c| c.gap).fold(f64::INFINITY, f64::min)
}

/// The same pile with the disks where `world` has them now.
fn settled(pile: &Pile, world: &World) -> Pile {
    Pile { centres: world.disks.world.clone(), ..pile.clone() }
}

#[derive(Clone, Copy, PartialEq)]
enum Grains {
    Clumps3,
    Disks,
}

impl Grains {
    fn name(self) -> &'static str {
        match self {
            Grains::Clumps3 => "clumps3",
            Grains::Disks => "disks",
        }
    }
}

fn method_name(m: SolverMethod) -> &'static str {
    match m {
        SolverMethod::Queue => "queue",
        SolverMethod::Sweep => "sweep",
    }
}

fn world_settings(method: SolverMethod, relative_residual: f64) -> WorldSettings {
    WorldSettings {
        solver: SolverSettings { relative_residual, ..SolverSettings::new(method, TOLERANCE, 2000) },
        // The scenes' default alert distance: the largest radius.
        alert_distance: R0 * (1.0 + JITTER),
        max_halvings: 4,
        max_displacement_fraction: 0.125,
        min_substeps: 1,
    }
}

/// A world with the pile's disks as clumps or single disks, a floor and two walls. The disks
/// keep the pile's order.
fn pile_world(pile: &Pile, grains: Grains, friction: bool, method: SolverMethod, relative_residual: f64) -> World {
    let mut table = FrictionTable::new(2);
    if friction {
        table.set(GRAIN, GRAIN, MU_GRAIN);
        table.set(GRAIN, WALL, MU_WALL);
    }
    let mut w = World::empty(table, Vec2::new(0.0, -G), world_settings(method, relative_residual));
    let h = 2.0 * pile.height;
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(pile.width, 0.0), WALL);
    w.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.0, h), WALL);
    w.add_wall(Vec2::new(pile.width, 0.0), Vec2::new(pile.width, h), WALL);
    let group = if grains == Grains::Clumps3 { 3 } else { 1 };
    for j in 0..pile.ny {
        for i0 in (0..pile.nx).step_by(group) {
            let disks: Vec<(Vec2, f64)> = (i0..i0 + group).map(|i| (pile.centres[j * pile.nx + i], pile.radii[j * pile.nx + i])).collect();
            w.add_grain(Vec2::zeros(), 0.0, &disks, RHO, GRAIN);
        }
    }
    w
}

fn dynamic_bodies(w: &World) -> usize {
    (0..w.bodies.len()).filter(|&k| w.bodies.is_dynamic(k)).count()
}

/// What a run of steps did.
#[derive(Default)]
struct StepRun {
    seconds: Vec<f64>,
    local_solves: u64,
    contacts: u64,
    retries: u64,
    unconverged: u64,
    rebuilds: u64,
    max_substeps: u32,
}

impl StepRun {
    /// Adds a later run of the same world to this one.
    fn absorb(&mut self, later: StepRun) {
        self.seconds.extend(later.seconds);
        self.local_solves += later.local_solves;
        self.contacts += later.contacts;
        self.retries += later.retries;
        self.unconverged += later.unconverged;
        self.rebuilds += later.rebuilds;
        self.max_substeps = self.max_substeps.max(later.max_substeps);
    }
}

fn steps(w: &mut World, n: usize, dt: f64) -> StepRun {
    steps_within(w, n, n, f64::INFINITY, dt, None)
}

/// Up to `max` steps of `dt`, stopping early once at least `min` steps are done and `budget`
/// wall seconds have passed; a progress line every 30 s when `label` is given.
fn steps_within(w: &mut World, min: usize, max: usize, budget: f64, dt: f64, label: Option<(&Instant, &str)>) -> StepRun {
    let (stats0, rebuilds0) = (w.stats, w.broad.rebuilds);
    let mut r = StepRun::default();
    let begin = Instant::now();
    let mut next_note = 30.0;
    for done in 0..max {
        let elapsed = begin.elapsed().as_secs_f64();
        if done >= min && elapsed >= budget {
            break;
        }
        if let Some((start, label)) = label {
            if elapsed >= next_note {
                progress!(start, "{label}: {done} steps in {elapsed:.0} s, last {:.2} s, KE/m = {:.2e} J/kg", r.seconds.last().copied().unwrap_or(0.0), w.specific_kinetic_energy());
                next_note += 30.0;
            }
        }
        let t = Instant::now();
        let n_sub = w.advance(dt);
        r.seconds.push(t.elapsed().as_secs_f64());
        r.max_substeps = r.max_substeps.max(n_sub);
        r.contacts += w.contacts.len() as u64;
    }
    r.local_solves = w.stats.local_solves - stats0.local_solves;
    r.retries = w.stats.retries - stats0.retries;
    r.unconverged = w.stats.unconverged - stats0.unconverged;
    r.rebuilds = w.broad.rebuilds - rebuilds0;
    r
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        0.5 * (s[m - 1] + s[m])
    }
}

/// The contact problem the next sub-step of length `dt` would solve: contacts detected and
/// warm-started as [`World::advance`] does (P = R_prev Δt), bodies at their free velocities.
fn next_problem(w: &World, dt: f64) -> (Bodies, Vec<Contact>) {
    let mut next = w.clone();
    next.detect(dt);
    next.free_velocity(dt);
    (next.bodies, next.contacts)
}

/// Least-squares slope and intercept of y against x.
fn fit_line(x: &[f64], y: &[f64]) -> (f64, f64) {
    let (mx, my) = (mean(x), mean(y));
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let b = if sxx > 0.0 { sxy / sxx } else { f64::NAN };
    (b, my - b * mx)
}

/// Exponent b of y ∝ n^b (log-log least squares).
fn exponent(n: &[f64], y: &[f64]) -> f64 {
    let ln = |v: &[f64]| v.iter().map(|a| a.ln()).collect::<Vec<_>>();
    fit_line(&ln(n), &ln(y)).0
}

// ---------------------------------------------------------------------------------------------
// 1. Contact-solve throughput

const THROUGHPUT_DISKS: usize = 3000;
const THROUGHPUT_SETTLE_STEPS: usize = 200;
const THROUGHPUT_WARMUP_STEPS: usize = 20;
const MIN_REPETITIONS: usize = 5;
const MAX_REPETITIONS: usize = 40;
const MIN_TIMED_SECONDS: f64 = 0.3;

fn contact_solve_throughput(start: &Instant) -> Value {
    let dt = CONTROL_DT;
    let pile = lattice(THROUGHPUT_DISKS, None);
    progress!(start, "throughput: settling the {}-disk pile as friction clumps ({} steps at dt = {:.1e} s after {} at {:.1e} s)", pile.centres.len(), THROUGHPUT_SETTLE_STEPS / 2, dt, THROUGHPUT_SETTLE_STEPS / 2, STEP_DT);
    let mut base = pile_world(&pile, Grains::Clumps3, true, SolverMethod::Queue, RELATIVE_RESIDUAL);
    let s1 = steps(&mut base, THROUGHPUT_SETTLE_STEPS / 2, STEP_DT);
    let s2 = steps(&mut base, THROUGHPUT_SETTLE_STEPS / 2, dt);
    progress!(start, "throughput: settled in {:.1} s, KE/m = {:.2e} J/kg", s1.seconds.iter().chain(&s2.seconds).sum::<f64>(), base.specific_kinetic_energy());
    let geometry = settled(&pile, &base);

    let mut variants = Vec::new();
    let mut baseline: Option<(f64, f64, u64)> = None;
    for (grains, friction) in [(Grains::Clumps3, true), (Grains::Clumps3, false), (Grains::Disks, true), (Grains::Disks, false)] {
        // The variant's own force network over a few steps from the common geometry, then the
        // problem of its next step, solved by each method from the same warm start.
        let mut w = pile_world(&geometry, grains, friction, SolverMethod::Queue, RELATIVE_RESIDUAL);
        let warm = steps(&mut w, THROUGHPUT_WARMUP_STEPS, dt);
        let (bodies, contacts) = next_problem(&w, dt);
        for method in [SolverMethod::Queue, SolverMethod::Sweep] {
            let settings = SolverSettings { method, ..w.settings.solver };
            let mut times = Vec::new();
            let mut work = Vec::new();
            let mut converged = true;
            let timed = Instant::now();
            while times.len() < MIN_REPETITIONS || (timed.elapsed().as_secs_f64() < MIN_TIMED_SECONDS && times.len() < MAX_REPETITIONS) {
                let mut b = bodies.clone();
                let mut c = contacts.clone();
                let t = Instant::now();
                let report = solve_contacts(black_box(&mut c), black_box(&mut b), dt, &settings);
                times.push(t.elapsed().as_secs_f64());
                black_box((&b, &c));
                work.push(report.local_solves);
                converged &= report.converged;
            }
            let local_solves = work[0];
            let seconds = median(&times);
            let rate = local_solves as f64 / seconds;
            let name = format!("{}_{}_{}", grains.name(), if friction { "friction" } else { "frictionless" }, method_name(method));
            if baseline.is_none() {
                baseline = Some((rate, seconds, local_solves));
            }
            let (b_rate, b_seconds, b_work) = baseline.expect("set above");
            progress!(
                start,
                "throughput: {name:32} {:6} contacts, {:9} local solves in {:8.3} ms: {:6.2} M solves/s ({:.2}× baseline){}",
                contacts.len(),
                local_solves,
                seconds * 1e3,
                rate * 1e-6,
                rate / b_rate,
                if converged { "" } else { ", NOT converged" }
            );
            variants.push(json!({
                "name": name,
                "grains": grains.name(),
                "friction": friction,
                "mu_grain_grain": if friction { MU_GRAIN } else { 0.0 },
                "mu_grain_wall": if friction { MU_WALL } else { 0.0 },
                "method": method_name(method),
                "bodies": dynamic_bodies(&w),
                "disks": w.disks.len(),
                "contacts": contacts.len(),
                "local_solves": local_solves,
                "local_solves_per_contact": local_solves as f64 / contacts.len() as f64,
                "converged": converged,
                "deterministic": work.iter().all(|&x| x == local_solves),
                "repetitions": times.len(),
                "seconds_per_solve": seconds,
                "seconds_per_solve_min": times.iter().copied().fold(f64::INFINITY, f64::min),
                "seconds_per_solve_max": times.iter().copied().fold(0.0, f64::max),
                "solves_per_second": rate,
                "nanoseconds_per_local_solve": 1e9 / rate,
                "warmup": {
                    "steps": THROUGHPUT_WARMUP_STEPS,
                    "mean_local_solves_per_step": warm.local_solves as f64 / THROUGHPUT_WARMUP_STEPS as f64,
                    "mean_seconds_per_step": mean(&warm.seconds),
                    "retried_sub_steps": warm.retries,
                    "unconverged_sub_steps": warm.unconverged,
                },
                "ratio_vs_baseline": {
                    "solves_per_second": rate / b_rate,
                    "seconds_per_solve": seconds / b_seconds,
                    "local_solves": local_solves as f64 / b_work as f64,
                },
            }));
        }
    }
    json!({
        "description": "Local contact solves per second in one solve_contacts call on a settled pile: the problem the next step would solve (contacts within the alert distance, force-based warm start, free velocities), cloned before each timed repetition; median over repetitions.",
        "baseline": "clumps3_friction_queue",
        "pile": {
            "disks": pile.centres.len(),
            "lattice": format!("{} rows of {} disks", pile.ny, pile.nx),
            "box_width_m": pile.width,
            "pile_height_m": pile.height,
            "radius_m": R0,
            "radius_jitter": JITTER,
            "lattice_gap_m": GAP,
            "geometry": "one settled geometry for every variant: the lattice settled as frictional 3-disk clumps (queue), then each variant rebuilt from those disk positions",
            "settle_steps": format!("{} at dt = {STEP_DT} s then {} at dt = {dt} s, clumps with friction", THROUGHPUT_SETTLE_STEPS / 2, THROUGHPUT_SETTLE_STEPS / 2),
            "settled_specific_kinetic_energy_J_per_kg": base.specific_kinetic_energy(),
            "warmup_steps_per_variant": THROUGHPUT_WARMUP_STEPS,
            "dt_s": dt,
            "tolerance_m": TOLERANCE,
            "max_work_per_contact": 2000,
        },
        "variants": variants,
    })
}

// ---------------------------------------------------------------------------------------------
// 2. Step time against the number of disks

/// Steps for one pile size: settle `settle` steps (fewer, but at least `min_settle`, once
/// `settle_budget` wall seconds have passed), then measure `measure` steps (at least
/// `min_measure` within `measure_budget` seconds). The budgets keep the bench near 10 minutes.
struct SizePlan {
    disks: usize,
    settle: usize,
    min_settle: usize,
    settle_budget: f64,
    measure: usize,
    min_measure: usize,
    measure_budget: f64,
}

/// Square piles of 1k to 30k disks. A 100k-disk square pile is left out (the 100k point is in
/// [`fixed_depth_plan`], on a pile 33 rows deep): released from rest, a lattice pile
/// builds its whole force network in its first steps at the tight floor of the relative
/// criterion, O(L²) sweeps over its L layers: its first steps took 17-80 s each, and after 22
/// steps one step ran for more than nine minutes (hitting the work cap and halving) before the
/// bench was stopped. The 30k pile's first four steps take 48 s.
///
/// The 10k and 30k piles settle for 2,000 and 2,400 steps (0.5 and 0.6 s): after 400 and 800 they
/// were still moving (KE/m 6e-7 and 5e-6 J/kg) and cost 1.26 and 1.40 local solves per contact
/// and step, 1.05 and 1.07 after these (2.66 against 3.30 ms and 10.2 against 13.2 ms per step).
fn step_plan(quick: bool) -> Vec<SizePlan> {
    let all = [
        SizePlan { disks: 1_000, settle: 400, min_settle: 400, settle_budget: 60.0, measure: 50, min_measure: 50, measure_budget: 30.0 },
        SizePlan { disks: 3_000, settle: 400, min_settle: 400, settle_budget: 60.0, measure: 50, min_measure: 50, measure_budget: 30.0 },
        SizePlan { disks: 10_000, settle: 2_000, min_settle: 400, settle_budget: 120.0, measure: 50, min_measure: 50, measure_budget: 30.0 },
        SizePlan { disks: 30_000, settle: 2_400, min_settle: 400, settle_budget: 200.0, measure: 40, min_measure: 20, measure_budget: 30.0 },
    ];
    all.into_iter().filter(|p| !quick || p.disks <= 10_000).collect()
}

/// Sizes also measured at the control step (1e-3 s), whose solves are far harder.
const CONTROL_MAX_DISKS: usize = 3_000;
const CONTROL_SETTLE: usize = 30;
const CONTROL_MEASURE: usize = 30;

/// One measured pile; `settled_flag` says whether it had all its planned settling steps.
fn point(w: &World, pile: &Pile, lattice_min_gap: f64, settled_flag: bool, settle: Value, run: &StepRun, dt: f64) -> Value {
    let n = run.seconds.len();
    json!({
        "disks": w.disks.len(),
        "grains": dynamic_bodies(w),
        "lattice": format!("{} rows of {} disks", pile.ny, pile.nx),
        "box_width_m": pile.width,
        "pile_height_m": pile.height,
        "lattice_min_gap_m": lattice_min_gap,
        "dt_s": dt,
        "settled": settled_flag,
        "settle": settle,
        "measured_steps": n,
        "seconds_per_step": mean(&run.seconds),
        "seconds_per_step_median": median(&run.seconds),
        "seconds_per_step_min": run.seconds.iter().copied().fold(f64::INFINITY, f64::min),
        "seconds_per_step_max": run.seconds.iter().copied().fold(0.0, f64::max),
        "local_solves_per_step": run.local_solves as f64 / n as f64,
        "contacts": run.contacts as f64 / n as f64,
        "local_solves_per_contact": run.local_solves as f64 / run.contacts.max(1) as f64,
        "nanoseconds_per_local_solve": 1e9 * run.seconds.iter().sum::<f64>() / run.local_solves.max(1) as f64,
        "max_substeps": run.max_substeps,
        "retried_sub_steps": run.retries,
        "unconverged_sub_steps": run.unconverged,
        "broad_phase_rebuilds": run.rebuilds,
        "specific_kinetic_energy_J_per_kg": w.specific_kinetic_energy(),
        "max_penetration_m": w.stats.max_penetration,
    })
}

fn fit(points: &[Value]) -> Value {
    let settled: Vec<Value> = points.iter().filter(|p| p["settled"].as_bool() == Some(true)).cloned().collect();
    let mut all = fit_points(points);
    if settled.len() < points.len() && settled.len() >= 2 {
        all["settled_only"] = fit_points(&settled);
        all["settled_only"]["disks"] = json!(settled.iter().map(|p| p["disks"].clone()).collect::<Vec<_>>());
    }
    all
}

fn fit_points(points: &[Value]) -> Value {
    if points.len() < 2 {
        return json!(null);
    }
    let get = |k: &str| points.iter().map(|p| p[k].as_f64().unwrap_or(f64::NAN)).collect::<Vec<_>>();
    let n = get("disks");
    let t = get("seconds_per_step");
    let work = get("local_solves_per_step");
    let nlogn: Vec<f64> = n.iter().map(|x| x * x.ln()).collect();
    let b = exponent(&n, &t);
    let b_nlogn = exponent(&n, &nlogn);
    json!({
        "model": "seconds_per_step = a * disks^b, least squares in log-log",
        "b": b,
        "b_median_times": exponent(&n, &get("seconds_per_step_median")),
        "b_local_solves": exponent(&n, &work),
        "b_nanoseconds_per_local_solve": exponent(&n, &get("nanoseconds_per_local_solve")),
        "b_n_log_n_reference": b_nlogn,
        "no_faster_than_n_log_n": b <= b_nlogn,
    })
}

fn step_time_vs_disks(start: &Instant, quick: bool, report: &mut Value, out: &Path) {
    size_series(start, step_plan(quick), None, CONTROL_MAX_DISKS, "step time", "step_time_vs_disks", step_section, report, out);
}

/// Rows of every pile of [`step_time_fixed_depth`]: those of the 1k-disk square pile.
const FIXED_DEPTH_ROWS: usize = 33;

/// Piles of 1k to 100k disks, all [`FIXED_DEPTH_ROWS`] rows deep (the 100k pile 3,030 disks
/// wide). A pile released from rest builds its force network in O(L²) sweeps over its L rows
/// (see [`step_plan`]), so at a fixed depth settling stays affordable and the series reaches
/// 100k disks, which the square piles cannot (the 100k pile settles its 400 steps in 51-55 s, 34 s
/// of them in its first two steps, against 0.3 s for the 1k pile).
fn fixed_depth_plan(quick: bool) -> Vec<SizePlan> {
    [1_000, 3_000, 10_000, 30_000, 100_000]
        .into_iter()
        .filter(|&n| !quick || n <= 10_000)
        .map(|disks| SizePlan { disks, settle: 400, min_settle: 400, settle_budget: 150.0, measure: 50, min_measure: 20, measure_budget: 30.0 })
        .collect()
}

fn step_time_fixed_depth(start: &Instant, quick: bool, report: &mut Value, out: &Path) {
    size_series(start, fixed_depth_plan(quick), Some(FIXED_DEPTH_ROWS), 0, "fixed depth", "step_time_vs_disks_fixed_depth", fixed_depth_section, report, out);
}

/// Rounds over which the sizes of a series are measured in turn: the host's speed drifts by
/// 10-30 % over minutes, and sizes measured one after the other took it into the fitted
/// exponent (the 33-row series gave from 1.08 to about 1.2 that way).
const MEASURE_ROUNDS: usize = 5;

/// A pile of a series, settled and waiting to be measured.
struct Settled {
    plan: SizePlan,
    pile: Pile,
    world: World,
    lattice_min_gap: f64,
    settle_steps: usize,
    settle_info: Value,
    run: StepRun,
}

/// One series of settled piles: each plan's pile (square, or `rows` deep) settled, then every
/// pile measured in turn for [`MEASURE_ROUNDS`] rounds of a share of its measured steps, then
/// those of at most `control_max` disks at the control step; the section `section` builds is
/// written to `report[key]`.
#[allow(clippy::too_many_arguments)]
fn size_series(start: &Instant, plans: Vec<SizePlan>, rows: Option<usize>, control_max: usize, label: &str, key: &str, section: fn(&[Value], &[Value]) -> Value, report: &mut Value, out: &Path) {
    let mut piles = Vec::new();
    for plan in plans {
        let pile = lattice(plan.disks, rows);
        let mut world = pile_world(&pile, Grains::Clumps3, true, SolverMethod::Queue, RELATIVE_RESIDUAL);
        let lattice_min_gap = min_gap(&world);
        progress!(start, "{label}: {} disks ({} clumps, {} rows), settling {} steps at dt = {STEP_DT:.1e} s (at least {}, within {:.0} s)", world.disks.len(), dynamic_bodies(&world), pile.ny, plan.settle, plan.min_settle, plan.settle_budget);
        let settle = steps_within(&mut world, plan.min_settle, plan.settle, plan.settle_budget, STEP_DT, Some((start, "settling")));
        let settle_steps = settle.seconds.len();
        let settle_info = json!({ "steps": settle_steps, "planned_steps": plan.settle, "dt_s": STEP_DT, "simulated_seconds": settle_steps as f64 * STEP_DT, "wall_seconds": settle.seconds.iter().sum::<f64>(), "local_solves": settle.local_solves, "retried_sub_steps": settle.retries, "unconverged_sub_steps": settle.unconverged });
        progress!(start, "{label}: {settle_steps} settling steps in {:.1} s, KE/m = {:.2e} J/kg", settle.seconds.iter().sum::<f64>(), world.specific_kinetic_energy());
        piles.push(Settled { plan, pile, world, lattice_min_gap, settle_steps, settle_info, run: StepRun::default() });
    }
    for round in 1..=MEASURE_ROUNDS {
        for p in piles.iter_mut() {
            let share = |n: usize| n.div_ceil(MEASURE_ROUNDS).max(1);
            let run = steps_within(&mut p.world, share(p.plan.min_measure), share(p.plan.measure), p.plan.measure_budget / MEASURE_ROUNDS as f64, STEP_DT, None);
            p.run.absorb(run);
        }
        progress!(start, "{label}: measuring, round {round} of {MEASURE_ROUNDS} done");
    }
    let mut points = Vec::new();
    let mut control = Vec::new();
    for Settled { plan, pile, mut world, lattice_min_gap, settle_steps, settle_info, run } in piles {
        let settled = settle_steps == plan.settle;
        let p = point(&world, &pile, lattice_min_gap, settled, settle_info.clone(), &run, STEP_DT);
        progress!(
            start,
            "{label}: {} disks: {:.3} ms/step (median {:.3}), {:.0} local solves/step ({:.2}/contact), {:.0} contacts",
            world.disks.len(),
            p["seconds_per_step"].as_f64().unwrap_or(0.0) * 1e3,
            p["seconds_per_step_median"].as_f64().unwrap_or(0.0) * 1e3,
            p["local_solves_per_step"].as_f64().unwrap_or(0.0),
            p["local_solves_per_contact"].as_f64().unwrap_or(0.0),
            p["contacts"].as_f64().unwrap_or(0.0)
        );
        points.push(p);
        if plan.disks <= control_max {
            progress!(start, "step time (control dt): {} disks, {} steps at dt = {CONTROL_DT:.0e} s, then measuring {}", world.disks.len(), CONTROL_SETTLE, CONTROL_MEASURE);
            let adapt = steps(&mut world, CONTROL_SETTLE, CONTROL_DT);
            let control_run = steps(&mut world, CONTROL_MEASURE, CONTROL_DT);
            let info = json!({ "steps": settle_steps + run.seconds.len() + CONTROL_SETTLE, "description": format!("the {STEP_DT} s settling and measured steps above, then {CONTROL_SETTLE} steps at {CONTROL_DT} s"), "wall_seconds_at_control_dt": adapt.seconds.iter().sum::<f64>(), "retried_sub_steps_at_control_dt": adapt.retries });
            let p = point(&world, &pile, lattice_min_gap, settled, info, &control_run, CONTROL_DT);
            progress!(
                start,
                "step time (control dt): {} disks: {:.1} ms/step (median {:.1}), {:.0} local solves/step ({:.1}/contact)",
                world.disks.len(),
                p["seconds_per_step"].as_f64().unwrap_or(0.0) * 1e3,
                p["seconds_per_step_median"].as_f64().unwrap_or(0.0) * 1e3,
                p["local_solves_per_step"].as_f64().unwrap_or(0.0),
                p["local_solves_per_contact"].as_f64().unwrap_or(0.0)
            );
            control.push(p);
        }
    }
    report[key] = section(&points, &control);
    write_report(out, report);
    let f = &report[key]["fit"];
    progress!(start, "{label}: exponent b = {:.3} (n log n reference {:.3}); local solves exponent {:.3}", f["b"].as_f64().unwrap_or(f64::NAN), f["b_n_log_n_reference"].as_f64().unwrap_or(f64::NAN), f["b_local_solves"].as_f64().unwrap_or(f64::NAN));
}

/// Sizes and settling steps of 2.5e-4 s of the comparison at a fixed normal residual.
const FIXED_MAX_DISKS: usize = 10_000;
const FIXED_SETTLE: usize = 300;
const FIXED_MEASURE: usize = 50;

/// The same lattice piles with the normal residual fixed at its upper bound (`relative_residual`
/// = 0, the solver before the relative criterion): they never come to rest.
fn step_time_fixed_residual(start: &Instant, report: &mut Value, out: &Path) {
    let mut points = Vec::new();
    for plan in step_plan(true).into_iter().filter(|p| p.disks <= FIXED_MAX_DISKS) {
        let pile = lattice(plan.disks, None);
        let mut w = pile_world(&pile, Grains::Clumps3, true, SolverMethod::Queue, 0.0);
        let lattice_min_gap = min_gap(&w);
        let settle = steps(&mut w, FIXED_SETTLE, STEP_DT);
        let settle_info = json!({ "steps": FIXED_SETTLE, "dt_s": STEP_DT, "simulated_seconds": FIXED_SETTLE as f64 * STEP_DT, "wall_seconds": settle.seconds.iter().sum::<f64>(), "local_solves": settle.local_solves });
        let run = steps(&mut w, FIXED_MEASURE, STEP_DT);
        let p = point(&w, &pile, lattice_min_gap, true, settle_info, &run, STEP_DT);
        progress!(
            start,
            "fixed normal residual: {} disks: {:.3} ms/step, {:.2} local solves/contact, KE/m = {:.2e} J/kg",
            w.disks.len(),
            p["seconds_per_step"].as_f64().unwrap_or(0.0) * 1e3,
            p["local_solves_per_contact"].as_f64().unwrap_or(0.0),
            w.specific_kinetic_energy()
        );
        points.push(p);
        report["step_time_vs_disks_fixed_residual"] = json!({
            "description": format!("As step_time_vs_disks up to {FIXED_MAX_DISKS} disks, with the normal residual fixed at normal_residual = {NORMAL_RESIDUAL} of the velocity tolerance (relative_residual = 0, the solver before its relative criterion): {FIXED_SETTLE} settling steps, then {FIXED_MEASURE} measured; the piles keep bouncing (specific_kinetic_energy_J_per_kg)."),
            "relative_residual": 0.0,
            "dt_s": STEP_DT,
            "points": points,
            "fit": fit(&points),
        });
        write_report(out, report);
    }
}

fn fixed_depth_section(points: &[Value], _control: &[Value]) -> Value {
    json!({
        "description": format!("As step_time_vs_disks, on piles of {FIXED_DEPTH_ROWS} rows whose width grows with the number of disks, up to 100k disks (the square piles stop at 30k: released from rest, a pile of L rows builds its force network in O(L²) sweeps)."),
        "rows": FIXED_DEPTH_ROWS,
        "grains": "3-disk clumps, friction 0.9 grain-grain, 0.3 grain-wall, queue solver, tolerance 1e-6 m",
        "dt_s": STEP_DT,
        "points": points,
        "fit": fit(points),
    })
}

fn step_section(points: &[Value], control: &[Value]) -> Value {
    json!({
        "description": "Mean wall time of one World::advance(dt) with n_sub = 1 (checked: max_substeps) on a lattice pile after settling steps at the same dt (fewer for the big piles, within a wall-time budget: see each point's settle), measured in 5 rounds that visit every size in turn, with the solver's default settings: relative_residual = 0.01, under which the piles rest (see specific_kinetic_energy; at a fixed normal residual they do not, see step_time_vs_disks_fixed_residual). One thread.",
        "grains": "3-disk clumps (three consecutive lattice disks of a row joined rigidly), friction 0.9 grain-grain, 0.3 grain-wall, queue solver, tolerance 1e-6 m",
        "pile": "roughly square triangular lattice between a floor and two walls (width ≈ height), radius 1.075e-3 m ± 5% deterministic jitter, horizontal spacing 2 r_max + 1e-7 m, each disk 1e-7 m above its highest support (other supports within the jitter, ≤ 0.2 mm): the pile compacts slightly while it settles",
        "dt_s": STEP_DT,
        "points": points,
        "fit": fit(points),
        "control_step": {
            "description": "The same worlds continued at the scenes' control step dt = 1e-3 s (n_sub = 1 at rest): a few steps to adapt, then measured. Solves need many more local solves per contact.",
            "dt_s": CONTROL_DT,
            "points": control,
            "fit": fit(control),
        },
    })
}

// ---------------------------------------------------------------------------------------------
// 3. Study columns

fn study_columns(start: &Instant) -> Value {
    let root = workspace_root();
    let scene_path = root.join("examples/dry_column.toml");
    let mut runs = Vec::new();
    for aspect in [1.0, 2.0] {
        let label = format!("A{aspect}");
        let out = root.join(format!("target/bench/column_{label}"));
        progress!(start, "columns: A = {aspect} ({}), output in {}", scene_path.display(), out.display());
        let mut loaded = match LoadedScene::load(&scene_path) {
            Ok(l) => l,
            Err(e) => {
                runs.push(json!({ "aspect_ratio": aspect, "error": e.to_string() }));
                continue;
            }
        };
        match loaded.scene.column.as_mut() {
            Some(column) => column.aspect_ratio = aspect,
            None => {
                runs.push(json!({ "aspect_ratio": aspect, "error": "examples/dry_column.toml has no [column] section" }));
                continue;
            }
        }
        let t = Instant::now();
        let result = run(&loaded, &RunOptions { out: out.clone(), quiet: true });
        let seconds = t.elapsed().as_secs_f64();
        let entry = match result {
            Ok(summary) => {
                let s = serde_json::to_value(&summary).unwrap_or(Value::Null);
                progress!(
                    start,
                    "columns: A = {aspect}: preparation {:.1} s, collapse {:.1} s, {} sub-steps, {} local solves, R* = {:.3}, status {}",
                    s["wall_seconds"]["preparation"].as_f64().unwrap_or(f64::NAN),
                    s["wall_seconds"]["collapse"].as_f64().unwrap_or(f64::NAN),
                    s["sub_steps"],
                    s["solver"]["local_solves"],
                    s["R_star"].as_f64().unwrap_or(f64::NAN),
                    s["status"]
                );
                json!({
                    "aspect_ratio": aspect,
                    "out": out.display().to_string(),
                    "status": s["status"],
                    "wall_seconds": {
                        "preparation": s["wall_seconds"]["preparation"],
                        "collapse": s["wall_seconds"]["collapse"],
                        "total_run": seconds,
                    },
                    "sub_steps": s["sub_steps"],
                    "local_solves": s["solver"]["local_solves"],
                    "retried_sub_steps": s["solver"]["retried_sub_steps"],
                    "unconverged_sub_steps": s["solver"]["unconverged_sub_steps"],
                    "R_star": s["R_star"],
                    "n_grains": s["n_grains"],
                    "n_disks": s["n_disks"],
                })
            }
            Err(e) => {
                progress!(start, "columns: A = {aspect} failed after {seconds:.1} s: {e}");
                json!({ "aspect_ratio": aspect, "out": out.display().to_string(), "error": e.to_string(), "total_run_seconds": seconds })
            }
        };
        runs.push(entry);
    }
    json!({
        "description": "examples/dry_column.toml with column.aspect_ratio set to 1 and 2, run by granular::run::run (quiet); figures from the returned Summary.",
        "scene": scene_path.display().to_string(),
        "runs": runs,
    })
}

// ---------------------------------------------------------------------------------------------

fn main() {
    let start = Instant::now();
    let opts = options();
    progress!(start, "granular solver bench{}{}; report: {}", if opts.quick { " (quick)" } else { "" }, if opts.columns { "" } else { ", no columns" }, opts.out.display());
    let mut report = json!({
        "bench": "granular/benches/solver.rs",
        "date": now_utc(),
        "machine": machine(),
        "options": { "quick": opts.quick, "columns": opts.columns },
    });

    report["contact_solve_throughput"] = contact_solve_throughput(&start);
    write_report(&opts.out, &report);

    step_time_vs_disks(&start, opts.quick, &mut report, &opts.out);
    step_time_fixed_depth(&start, opts.quick, &mut report, &opts.out);
    step_time_fixed_residual(&start, &mut report, &opts.out);

    report["study_columns"] = if opts.columns {
        study_columns(&start)
    } else {
        json!({ "skipped": if opts.quick { "--quick" } else { "--no-columns" } })
    };
    report["bench_wall_seconds"] = json!(start.elapsed().as_secs_f64());
    write_report(&opts.out, &report);
    progress!(start, "done; report written to {}", opts.out.display());
}
