//! `granular run SCENE [--out DIR] [--quiet]`: runs a dry scene with the granular solver alone.
//! `granular couple --run ID --scene FILE --out DIR`: the granular process of a coupled run
//! (docs/protocol.md), normally launched by `coupler run`.

use clap::{Parser, Subcommand};
use granular::adapter::{couple, CoupleOptions};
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
    /// Take part in a coupled run as its granular process.
    Couple {
        /// The run's id (its services are grainflow/<ID>/…).
        #[arg(long)]
        run: String,
        /// Granular scene file (as written by the coupler).
        #[arg(long)]
        scene: PathBuf,
        /// Folder of this solver's scene.toml, packing.json and summary.json.
        #[arg(long)]
        out: PathBuf,
        /// Folder whose vtk/ receives the particle series (default: --out).
        #[arg(long)]
        vtk_root: Option<PathBuf>,
        /// Volume the fluid sees per disk, as a fraction of π r².
        #[arg(long, default_value_t = 1.0)]
        volume_scale: f64,
        /// Seconds to wait for the coupler's START after READY.
        #[arg(long, default_value = "60", value_parser = schemas::session::parse_seconds)]
        startup_timeout: std::time::Duration,
    },
}

fn main() -> ExitCode {
    let (scene, out, quiet) = match Cli::parse().command {
        Command::Run { scene, out, quiet } => (scene, out, quiet),
        Command::Couple { run, scene, out, vtk_root, volume_scale, startup_timeout } => {
            let vtk_root = vtk_root.unwrap_or_else(|| out.clone());
            let options = CoupleOptions { run, scene, out, vtk_root, volume_scale, startup_timeout };
            return match couple(&options) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("granular: error: {e}");
                    ExitCode::FAILURE
                }
            };
        }
    };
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
