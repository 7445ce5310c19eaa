//! `coupler run [SCENE] [--out DIR] [--quiet]`: the user's entry point. It will launch and couple
//! the granular and fluid processes a scene needs (DESIGN.md §5); a dry scene needs only the
//! granular solver, which runs in this process. Without SCENE it runs the built-in default scene.

use clap::{Parser, Subcommand};
use granular::run::{print_summary, run, RunOptions};
use granular::scene::LoadedScene;
use std::path::PathBuf;
use std::process::ExitCode;

/// The built-in default scene: the study's dry column at aspect ratio A = 1.
const DEFAULT_SCENE: &str = include_str!("../../examples/default.toml");

#[derive(Parser)]
#[command(version, about = "Grainflow coupler: runs a scene with the solvers it needs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (default: the built-in dry column) and write its outputs.
    Run {
        /// Scene file (TOML); omitted: the built-in default scene (examples/default.toml).
        scene: Option<PathBuf>,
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
    let loaded = match &scene {
        Some(path) => LoadedScene::load(path),
        None => LoadedScene::from_text(DEFAULT_SCENE, "default"),
    };
    let result = loaded.map_err(Into::into).and_then(|loaded| {
        let out = out.unwrap_or_else(|| PathBuf::from("out").join(loaded.name()));
        if !quiet {
            eprintln!("running scene `{}` into {}", loaded.name(), out.display());
        }
        run(&loaded, &RunOptions { out, quiet })
    });
    match result {
        Ok(summary) => {
            print_summary(&summary);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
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
