//! The command line of a solver process: `run SCENE [--out DIR] [--quiet]`, the solver alone, and
//! `couple --run ID --scene FILE --out DIR [--vtk-root DIR] [--startup-timeout S]`, the solver as
//! a process of a coupled run (docs/protocol.md), launched by `coupler run`; and the exit code of
//! either. A solver adds its own `couple` arguments as the type parameter of [`SolverCommand`].

use clap::{Args, Subcommand};
use std::fmt::Display;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The two commands of a solver binary; `C`: the solver's own `couple` arguments.
#[derive(Subcommand)]
pub enum SolverCommand<C: Args> {
    /// Run a scene with this solver alone and write its outputs.
    Run {
        /// Scene file (TOML).
        scene: PathBuf,
        #[command(flatten)]
        output: RunOutput,
    },
    /// Take part in a coupled run as this solver's process.
    Couple {
        #[command(flatten)]
        session: CoupleArgs,
        #[command(flatten)]
        solver: C,
    },
}

/// Where a `run` command writes, and whether it shows its progress.
#[derive(Args)]
pub struct RunOutput {
    /// Output folder (default: out/<scene name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl RunOutput {
    /// `--out`, or `out/<scene name>`.
    pub fn folder(&self, scene_name: &str) -> PathBuf {
        self.out.clone().unwrap_or_else(|| PathBuf::from("out").join(scene_name))
    }
}

/// The arguments the coupler gives every solver's `couple` command.
#[derive(Args)]
pub struct CoupleArgs {
    /// The run's id (its services are grainflow/<ID>/…).
    #[arg(long)]
    pub run: String,
    /// This solver's scene file (as written by the coupler).
    #[arg(long)]
    pub scene: PathBuf,
    /// Folder of this solver's own outputs (its scene.toml and summary.json among them).
    #[arg(long)]
    pub out: PathBuf,
    /// Folder whose vtk/ receives this solver's series (default: --out).
    #[arg(long)]
    pub vtk_root: Option<PathBuf>,
    /// Seconds to wait for the coupler's START after READY.
    #[arg(long, default_value = "60", value_parser = crate::session::parse_seconds)]
    pub startup_timeout: Duration,
}

impl CoupleArgs {
    /// `--vtk-root`, or `--out`.
    pub fn vtk_root(&self) -> PathBuf {
        self.vtk_root.clone().unwrap_or_else(|| self.out.clone())
    }
}

/// Success, or failure after `{who}error: {e}` on stderr; `who` (e.g. `"granular: "`) tells a
/// coupled run's processes apart on the stderr they share.
pub fn exit_code<E: Display>(who: &str, result: Result<(), E>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{who}error: {e}");
            ExitCode::FAILURE
        }
    }
}
