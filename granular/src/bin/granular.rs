//! `granular run SCENE [--out DIR] [--quiet]`: runs a dry scene with the granular solver alone.

use clap::{Parser, Subcommand};
use granular::run::{run, RunOptions};
use granular::scene::LoadedScene;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(version, about = "Grainflow granular solver (NSCD, Moreau–Jean)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a dry scene to rest and write its outputs.
    Run {
        /// Scene file (TOML).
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
    let Command::Run { scene, out, quiet } = Cli::parse().command;
    let result = LoadedScene::load(&scene).map_err(Into::into).and_then(|loaded| {
        let out = out.unwrap_or_else(|| PathBuf::from("out").join(loaded.name()));
        run(&loaded, &RunOptions { out, quiet })
    });
    match result {
        Ok(summary) => {
            granular::run::print_summary(&summary);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
