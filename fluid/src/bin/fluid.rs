//! `fluid run SCENE [--out DIR] [--quiet]`: runs a fluid scene with the fluid solver alone.

use clap::{Parser, Subcommand};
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
    let Command::Run { scene, out, quiet } = cli.command;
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
