//! `fluid run SCENE [--out DIR] [--quiet]`: runs a fluid scene with the fluid solver alone.
//! `fluid couple --run ID --scene FILE --out DIR`: the fluid process of a coupled run
//! (docs/protocol.md), normally launched by `coupler run`.

use clap::{Parser, Subcommand};
use fluid::adapter::{couple, CoupleOptions};
use fluid::run::{print_summary, run, RunOptions};
use fluid::scene::LoadedScene;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(version, about = "Grainflow fluid solver (volume-averaged Navier–Stokes, stabilised P1–P1 FEM)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a fluid scene (steady or unsteady) and write its outputs.
    Run {
        /// Scene file (TOML); every key is described in examples/fluid_reference.toml.
        scene: PathBuf,
        /// Output folder (default: out/<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Take part in a coupled run as its fluid process.
    Couple {
        /// The run's id (its services are grainflow/<ID>/…).
        #[arg(long)]
        run: String,
        /// Fluid scene file (as written by the coupler).
        #[arg(long)]
        scene: PathBuf,
        /// Coupling settings file (porosity method, min_porosity, drag_exponent); default: defaults.
        #[arg(long)]
        coupling: Option<PathBuf>,
        /// Folder of this solver's scene.toml and summary.json.
        #[arg(long)]
        out: PathBuf,
        /// Folder whose vtk/ receives the fluid series (default: --out).
        #[arg(long)]
        vtk_root: Option<PathBuf>,
        /// Seconds to wait for the coupler's START after READY.
        #[arg(long, default_value = "60", value_parser = schemas::session::parse_seconds)]
        startup_timeout: std::time::Duration,
    },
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
    let (scene, out, quiet) = match cli.command {
        Command::Run { scene, out, quiet } => (scene, out, quiet),
        Command::Couple { run, scene, coupling, out, vtk_root, startup_timeout } => {
            let vtk_root = vtk_root.unwrap_or_else(|| out.clone());
            return match couple(&CoupleOptions { run, scene, coupling, out, vtk_root, startup_timeout }) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("fluid: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
    };
    let result = LoadedScene::load(&scene).map_err(Into::into).and_then(|loaded| {
        let out = out.unwrap_or_else(|| PathBuf::from("out").join(loaded.name()));
        run(&loaded, &RunOptions { out: out.clone(), quiet }).map(|summary| (summary, out))
    });
    match result {
        Ok((summary, out)) => {
            print_summary(&summary);
            println!("  outputs in {}", out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
