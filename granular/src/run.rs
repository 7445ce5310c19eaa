//! A whole dry run of a scene: the [`GranularParticipant`] prepared, stepped to rest with VTK
//! frames and a progress bar, and finished (settled packing, `summary.json`).

use crate::geometry::Vec2;
use crate::measure::OrientationHistogram;
use crate::output::summary::{Orientations, SolverFigures, Summary, WallSeconds};
use crate::output::vtk::VtkError;
use crate::output::write_atomic;
use crate::participant::GranularParticipant;
use crate::pipeline::World;
use crate::scene::{LoadedScene, SceneError};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// No progress bar.
    pub quiet: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("{path}: {source}", path = .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Vtk(#[from] VtkError),
    /// The simulation itself broke down; the files written so far are valid.
    #[error("run failed at t = {time:.6} s: {reason} (outputs so far are in {out})", out = .out.display())]
    Diverged { time: f64, reason: String, out: PathBuf },
}

/// Runs a dry scene to rest (or to `time.max_time`) and returns its summary.
pub fn run(loaded: &LoadedScene, options: &RunOptions) -> Result<Summary, RunError> {
    let mut p = GranularParticipant::initialize(loaded, &options.out, &options.out, options.quiet)?;
    let scene = &loaded.scene;
    let bar = collapse_bar(options.quiet, scene.time.max_time);
    let criterion = scene.time.rest_criterion();
    let start = Instant::now();
    let mut next_frame = scene.output.interval;
    let outcome = loop {
        if let Err(e) = p.step(criterion.dt) {
            break Err(e);
        }
        let w = &p.world;
        if scene.output.interval > 0.0 && w.time >= next_frame - 1e-12 {
            if let Err(e) = p.write_frame() {
                break Err(e);
            }
            next_frame += scene.output.interval;
        }
        let w = &p.world;
        bar.set_position((w.time * 1e3) as u64);
        let rate = w.stats.sub_steps as f64 / start.elapsed().as_secs_f64().max(1e-9);
        bar.set_message(format!("{:.0} sub-steps/s, {} contacts, KE/m = {:.2e} J/kg", rate, w.contacts.len(), w.specific_kinetic_energy()));
        if let Some(rest) = criterion.stop(w.time, w.specific_kinetic_energy()) {
            break Ok(rest);
        }
    };
    bar.finish_and_clear();
    let status = match &outcome {
        Ok(true) => "rest".to_string(),
        Ok(false) => "max_time".to_string(),
        Err(e) => format!("failed: {e}"),
    };
    let summary = p.finish(status, None)?;
    outcome.map(|_| summary)
}

/// Two grains belong to one deposit when their disks are closer than 5% of the smallest radius.
pub(crate) fn link_gap(world: &World) -> f64 {
    0.05 * world.disks.min_radius()
}

/// The gate is taken out at once (lift velocity 0) or lifted at the given velocity.
pub(crate) fn open_gate(world: &mut World, gate: usize, lift_velocity: f64) {
    if lift_velocity > 0.0 {
        let body = world.segments.body[gate] as usize;
        world.bodies.velocity[body] = Vec2::new(0.0, lift_velocity);
    } else {
        world.remove_segment(gate);
    }
}

/// A non-finite state, reported instead of written on.
pub(crate) fn breakdown(world: &World) -> Option<String> {
    let k = (0..world.bodies.len()).find(|&k| !(world.bodies.position[k].iter().all(|v| v.is_finite()) && world.bodies.velocity[k].iter().all(|v| v.is_finite())))?;
    Some(format!("body {k} has a non-finite position or velocity"))
}

/// Figures of the column at t = 0.
pub(crate) struct Initial {
    orientation: OrientationHistogram,
    height: f64,
    area_fraction: f64,
}

pub(crate) fn snapshot(world: &World, r_i: f64, bin: f64) -> Initial {
    let d = &world.disks;
    let height = (0..d.len()).map(|i| d.world[i].y + d.radius[i]).fold(0.0, f64::max);
    let area: f64 = d.radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
    Initial { orientation: orientations(world, bin), height, area_fraction: area / (r_i * height) }
}

fn orientations(world: &World, bin: f64) -> OrientationHistogram {
    let b = &world.bodies;
    let angles: Vec<f64> = (0..b.len()).filter(|&k| b.is_dynamic(k)).map(|k| b.angle[k]).collect();
    OrientationHistogram::new(&angles, bin)
}

pub(crate) fn summarise(loaded: &LoadedScene, world: &World, initial: &Initial, status: String, steps: u64, preparation: f64, collapse: f64) -> Summary {
    let scene = &loaded.scene;
    Summary {
        scene: loaded.name().to_string(),
        status,
        n_grains: (0..world.bodies.len()).filter(|&k| world.bodies.is_dynamic(k)).count(),
        n_disks: world.disks.len(),
        r_i: 0.0,
        r_f: 0.0,
        r_star: 0.0,
        final_height: 0.0,
        initial_height: initial.height,
        deposit_grains: 0,
        initial_area_fraction: initial.area_fraction,
        simulated_time: world.time,
        steps,
        sub_steps: world.stats.sub_steps,
        wall_seconds: WallSeconds { preparation, collapse },
        preparation: Vec::new(),
        solver: SolverFigures {
            method: format!("{:?}", scene.solver.method).to_lowercase(),
            tolerance: scene.solver.tolerance,
            local_solves: world.stats.local_solves,
            retried_sub_steps: world.stats.retries,
            unconverged_sub_steps: world.stats.unconverged,
            max_penetration: world.stats.max_penetration,
            broad_phase_rebuilds: world.broad.rebuilds,
        },
        orientation: Orientations { initial: initial.orientation.clone(), last: orientations(world, scene.output.histogram_bin) },
        session: None,
    }
}

pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    write_atomic(path, bytes).map_err(|source| RunError::Io { path: path.to_path_buf(), source })
}

pub(crate) fn spinner(quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}").expect("valid template"));
    bar
}

fn collapse_bar(quiet: bool, max_time: f64) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new((max_time * 1e3) as u64);
    bar.set_style(
        ProgressStyle::with_template("collapse [{elapsed_precise}] {bar:30} t = {pos} ms / {len} ms, {msg}")
            .expect("valid template"),
    );
    bar
}

/// The headline figures of a run, for the terminal.
pub fn print_summary(s: &Summary) {
    println!("{}: {} after {:.3} s simulated ({} sub-steps)", s.scene, s.status, s.simulated_time, s.sub_steps);
    println!("  {} grains, {} disks; R_i = {:.4} m, R_f = {:.4} m, R* = {:.3}", s.n_grains, s.n_disks, s.r_i, s.r_f, s.r_star);
    println!("  height {:.4} m → {:.4} m; final orientation mean {:.1}°, std {:.1}°", s.initial_height, s.final_height, s.orientation.last.mean.to_degrees(), s.orientation.last.std.to_degrees());
    println!(
        "  wall time: preparation {:.1} s, collapse {:.1} s; {} local solves, {} retried and {} unconverged sub-steps",
        s.wall_seconds.preparation, s.wall_seconds.collapse, s.solver.local_solves, s.solver.retried_sub_steps, s.solver.unconverged_sub_steps
    );
}
