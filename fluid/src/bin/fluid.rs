//! `fluid run SCENE [--out DIR] [--quiet]`: runs a fluid scene with the fluid solver alone.
//! `fluid couple --run ID --scene FILE --out DIR`: the fluid process of a coupled run
//! (docs/protocol.md), normally launched by `coupler run`.

use clap::{Args, Parser};
use fluid::adapter::{couple, CoupleOptions};
use fluid::run::{print_summary, run, RunOptions};
use fluid::scene::LoadedScene;
use schemas::cli::{exit_code, SolverCommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    version,
    about = "Grainflow fluid solver (volume-averaged Navier–Stokes, stabilised P1–P1 FEM)",
    after_help = "Every key of a scene file is described in examples/fluid_reference.toml."
)]
struct Cli {
    #[command(subcommand)]
    command: SolverCommand<FluidArgs>,
}

/// The fluid solver's own `couple` arguments.
#[derive(Args)]
struct FluidArgs {
    /// Coupling settings file (porosity method, min_porosity, drag_exponent); default: defaults.
    #[arg(long)]
    coupling: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // Help and version go to stdout with success; usage errors exit with 1 like every
            // other error.
            let _ = e.print();
            return if e.use_stderr() { ExitCode::FAILURE } else { ExitCode::SUCCESS };
        }
    };
    match cli.command {
        SolverCommand::Run { scene, output } => {
            let result = LoadedScene::load(&scene).map_err(Into::into).and_then(|loaded| {
                let out = output.folder(loaded.name());
                run(&loaded, &RunOptions { out: out.clone(), quiet: output.quiet }).map(|summary| (summary, out))
            });
            exit_code(
                "",
                result.map(|(summary, out)| {
                    print_summary(&summary);
                    println!("  outputs in {}", out.display());
                }),
            )
        }
        SolverCommand::Couple { session, solver } => {
            let options = CoupleOptions { vtk_root: session.vtk_root(), run: session.run, scene: session.scene, coupling: solver.coupling, out: session.out, startup_timeout: session.startup_timeout };
            exit_code("fluid: ", couple(&options))
        }
    }
}
