//! `granular run SCENE [--out DIR] [--quiet]`: runs a dry scene with the granular solver alone.
//! `granular couple --run ID --scene FILE --out DIR`: the granular process of a coupled run
//! (docs/protocol.md), normally launched by `coupler run`.

use clap::{Args, Parser};
use granular::adapter::{couple, CoupleOptions};
use granular::run::{run, RunOptions};
use granular::scene::LoadedScene;
use schemas::cli::{exit_code, SolverCommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(version, about = "Grainflow granular solver (NSCD, Moreau–Jean)")]
struct Cli {
    #[command(subcommand)]
    command: SolverCommand<GranularArgs>,
}

/// The granular solver's own `couple` arguments.
#[derive(Args)]
struct GranularArgs {
    /// Volume the fluid sees per disk, as a fraction of π r².
    #[arg(long, default_value_t = 1.0)]
    volume_scale: f64,
}

fn main() -> ExitCode {
    match Cli::parse().command {
        SolverCommand::Run { scene, output } => {
            let result = LoadedScene::load(&scene).map_err(Into::into).and_then(|loaded| run(&loaded, &RunOptions { out: output.folder(loaded.name()), quiet: output.quiet }));
            exit_code("", result.map(|summary| granular::run::print_summary(&summary)))
        }
        SolverCommand::Couple { session, solver } => {
            let options = CoupleOptions { vtk_root: session.vtk_root(), run: session.run, scene: session.scene, out: session.out, volume_scale: solver.volume_scale, startup_timeout: session.startup_timeout };
            exit_code("granular: ", couple(&options))
        }
    }
}
