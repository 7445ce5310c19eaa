//! `coupler run [SCENE] [--out DIR] [--quiet] [--wait-for-solvers] [--compare-dry] [--placement shared|free]`: the user's
//! entry point. It launches the solvers a scene needs as child processes (a dry scene: the
//! granular solver only), couples them over iceoryx2 and records every exchange to
//! `DIR/exchange.mcap` (docs/design.md §5, docs/protocol.md). Without SCENE it runs the built-in
//! default scene, an immersed column collapse.
//!
//! `coupler replay LOG --solver granular|fluid [--check] [--out DIR]`: re-runs one solver alone
//! against a log's recorded messages and, with `--check`, compares every message it publishes
//! with the recorded one, bit for bit (`coupler::replay`). Exit code 1 on an error, 3 on a
//! mismatch.

use clap::{Parser, Subcommand};
use coupler::drive::{drive, run_id, CoupleError, DriveOptions, Outcome};
use coupler::placement::Placement;
use coupler::replay::{replay, ReplayOptions, ReplayReport};
use coupler::scene::CoupledScene;
use coupler::summary::{CoupledSummary, DryComparison};
use schemas::cli::RunOutput;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The built-in default scene: the study's column at A = 1 collapsing under water.
const DEFAULT_SCENE: &str = include_str!("../../examples/default.toml");

#[derive(Parser)]
#[command(version, about = "Grainflow coupler: runs a scene with the solvers it needs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (default: the built-in immersed column) and write its outputs.
    Run {
        /// Scene file (TOML, examples/coupled_reference.toml); omitted: examples/default.toml.
        scene: Option<PathBuf>,
        #[command(flatten)]
        output: RunOutput,
        /// Do not launch the solvers: print their command lines and wait for them.
        #[arg(long)]
        wait_for_solvers: bool,
        /// After an immersed run, run the same grains dry and compare R* (in the summary).
        #[arg(long)]
        compare_dry: bool,
        /// Where the launched solvers run: `shared`, both on one CPU and the coupler on the
        /// others (they take turns, docs/protocol.md §8); `free`, wherever the kernel puts them.
        #[arg(long, value_enum, default_value_t = Placement::Shared)]
        placement: Placement,
    },
    /// Re-run one solver alone, fed with the recorded messages of a log (the coupler's and the
    /// other solver's); with --check, compare each message it publishes with the recorded one,
    /// bit for bit. Exit code 1 on an error, 3 on a mismatch (the first one is named).
    Replay {
        /// The log of a run (`<out>/exchange.mcap`); it holds the scene and protocol version.
        log: PathBuf,
        /// The solver to run.
        #[arg(long, value_enum)]
        solver: ReplaySolver,
        /// Compare every published message with the log (refuses a truncated log).
        #[arg(long)]
        check: bool,
        /// Folder of the solver's inputs and outputs (default: out/replay-<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ReplaySolver {
    Granular,
    Fluid,
}

fn main() -> ExitCode {
    let (scene, output, wait_for_solvers, compare_dry, placement) = match Cli::parse().command {
        Command::Run { scene, output, wait_for_solvers, compare_dry, placement } => (scene, output, wait_for_solvers, compare_dry, placement),
        Command::Replay { log, solver, check, out } => {
            let solver = match solver {
                ReplaySolver::Granular => schemas::protocol::Role::Granular,
                ReplaySolver::Fluid => schemas::protocol::Role::Fluid,
            };
            return replay_main(&ReplayOptions { log, solver, check, out });
        }
    };
    let loaded = match &scene {
        Some(path) => CoupledScene::load(path),
        None => CoupledScene::from_text(DEFAULT_SCENE, "default"),
    };
    let scene = match loaded {
        Ok(scene) => scene,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let (out, quiet) = (output.folder(&scene.name), output.quiet);
    if !quiet {
        let kind = if scene.is_immersed() { "immersed: granular + fluid processes" } else { "dry: granular process" };
        eprintln!("running scene `{}` ({kind}) into {}", scene.name, out.display());
    }
    let options = DriveOptions { out: out.clone(), quiet, by_hand: wait_for_solvers, placement };
    match run(&scene, &options, compare_dry) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            eprintln!("outputs so far (valid files) are in {}", out.display());
            ExitCode::FAILURE
        }
    }
}

/// Drives the run, writes `summary.json` whatever happens (again after the dry comparison),
/// and prints it.
fn run(scene: &CoupledScene, options: &DriveOptions, compare_dry: bool) -> Result<(), Box<dyn std::error::Error>> {
    let run = run_id();
    let result = drive(scene, options, &run);
    let (outcome, status) = match &result {
        Ok(o) => (o.clone(), o.status.clone()),
        Err(e) => (Outcome { run: run.clone(), ..Outcome::default() }, format!("failed: {e}")),
    };
    let mut summary = CoupledSummary::gather(scene, &options.out, &outcome, status);
    let write = |summary: &CoupledSummary| summary.write(&options.out).map_err(|e| format!("{}: {e}", options.out.join("summary.json").display()));
    write(&summary)?;
    result.map_err(|e: CoupleError| Box::new(e) as Box<dyn std::error::Error>)?;
    if compare_dry && scene.is_immersed() {
        summary.dry = Some(dry_comparison(scene, &options.out, options.quiet, summary.r_star)?);
        write(&summary)?;
    }
    summary.print();
    println!("  outputs in {}", options.out.display());
    Ok(())
}

/// `coupler replay`: the report on stdout, or the error on stderr.
fn replay_main(options: &ReplayOptions) -> ExitCode {
    let what = if options.check { "checking" } else { "replaying" };
    eprintln!("{what} the {} solver against {}", options.solver.name(), options.log.display());
    match replay(options) {
        Ok(report) => {
            print_replay(&report);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(if e.is_mismatch() { 3 } else { 1 })
        }
    }
}

fn print_replay(r: &ReplayReport) {
    let total: usize = r.published.values().sum();
    let per_topic = r.published.iter().map(|(t, n)| format!("{n} {t}")).collect::<Vec<_>>().join(", ");
    println!("replayed the {} solver of run {} (scene `{}`) from {} as run {}", r.solver.name(), r.recorded_run, r.name, r.log.display(), r.run);
    println!("  {} steps; {} messages sent to it; {total} published by it ({per_topic})", r.steps, r.sent);
    if r.truncated {
        println!("  the log is truncated (no footer): its {} complete steps were replayed, then FINISH", r.steps);
    }
    if r.aborted {
        println!("  the recorded run failed (it ends with ABORT): replayed up to its ABORT");
    }
    match r.matched {
        Some(n) => println!("  check: {n} of {total} messages matched the log bit for bit (statuses: kind, role, step and counts)"),
        None => println!("  not checked (--check compares every message with the log)"),
    }
    if let Some(exit) = &r.exit {
        println!("  the solver ended: {exit}");
    }
    println!("  outputs in {}", r.out.display());
}

/// The scene's grains collapsing dry, in `out/dry`.
fn dry_comparison(scene: &CoupledScene, out: &Path, quiet: bool, immersed: Option<f64>) -> Result<DryComparison, Box<dyn std::error::Error>> {
    let dry_out = out.join("dry");
    if !quiet {
        eprintln!("dry run of the same grains into {}", dry_out.display());
    }
    let dry = granular::run::run(&scene.grains, &granular::run::RunOptions { out: dry_out.clone(), quiet })?;
    let ratio = immersed.map_or(f64::NAN, |r| r / dry.r_star);
    Ok(DryComparison { r_star: dry.r_star, ratio, out: dry_out.display().to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_scene_is_valid() {
        let scene = coupler::scene::CoupledScene::from_text(DEFAULT_SCENE, "default").expect("built-in scene must validate");
        assert_eq!(scene.name, "default");
        assert!(scene.grains.scene.column.is_some());
    }
}
