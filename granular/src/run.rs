//! A whole dry run of a scene: prepare (or load) the column, open the gate, collapse to rest,
//! write VTK frames, the settled packing and `summary.json`, with a progress bar.

use crate::measure::{Mobility, OrientationHistogram};
use crate::output::packing::Packing;
use crate::output::summary::{Orientations, SolverFigures, Summary, WallSeconds};
use crate::output::vtk::{VtkError, VtkSeries};
use crate::output::write_atomic;
use crate::pipeline::{SubstepForces, World};
use crate::scene::{build_world, LoadedScene, SceneError};
use crate::geometry::Vec2;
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

/// The granular participant of a run: `initialize` (prepare or load the column, open the gate,
/// write frame 0) → `advance(dt)` per control or coupled step → `finalize` (last frame,
/// mobility, `summary.json`). A dry run drives it to rest; the coupler drives it step by step.
pub struct Participant {
    pub loaded: LoadedScene,
    pub world: World,
    pub out: PathBuf,
    r_i: f64,
    initial: Initial,
    vtk: VtkSeries,
    pub steps: u64,
    preparation_seconds: f64,
    stages: Vec<crate::scene::PreparationStage>,
    started: Instant,
    /// Sub-step forces of this step's prediction ([`Participant::predict`]), empty without one.
    pub(crate) prediction: SubstepForces,
    /// A coupled run's session timing, for `summary.json` (set by the adapter).
    pub session: Option<schemas::session::Timing>,
}

impl Participant {
    /// Prepares the scene's column (with a spinner unless `quiet`), writes `scene.toml` and
    /// `packing.json` into `out`, the walls and frame 0 into `vtk_root/vtk`, and opens the gate:
    /// t = 0 of the collapse.
    pub fn initialize(loaded: &LoadedScene, out: &Path, vtk_root: &Path, quiet: bool) -> Result<Self, RunError> {
        std::fs::create_dir_all(out).map_err(|source| RunError::Io { path: out.to_path_buf(), source })?;
        write_file(&out.join("scene.toml"), loaded.resolved_toml().as_bytes())?;
        let scene = &loaded.scene;
        let prep_bar = spinner(quiet);
        let prepared = build_world(loaded, &mut |stage, w| {
            prep_bar.set_message(format!("preparing: {stage} t = {:.3} s, {} contacts, KE/m = {:.2e} J/kg", w.time, w.contacts.len(), w.specific_kinetic_energy()));
            prep_bar.tick();
        })?;
        prep_bar.finish_and_clear();
        let mut world = prepared.world;
        Packing::from_world(&world).write(&out.join("packing.json")).map_err(|source| RunError::Io { path: out.join("packing.json"), source })?;
        world.time = 0.0;
        world.stats = Default::default();
        open_gate(&mut world, prepared.gate, scene.gate.lift_velocity);
        let initial = snapshot(&world, prepared.r_i, scene.output.histogram_bin);
        let mut vtk = VtkSeries::create(vtk_root)?;
        vtk.write_walls(&world)?;
        vtk.write_frame(&world)?;
        Ok(Self {
            loaded: loaded.clone(),
            world,
            out: out.to_path_buf(),
            r_i: prepared.r_i,
            initial,
            vtk,
            steps: 0,
            preparation_seconds: prepared.preparation_seconds,
            stages: prepared.stages,
            started: Instant::now(),
            prediction: SubstepForces::default(),
            session: None,
        })
    }

    /// One step of `dt` in the sub-steps of the rule of DESIGN.md §2, with the external loads
    /// currently set on the world. A non-finite state is an error (the files so far stay valid).
    pub fn advance(&mut self, dt: f64) -> Result<u32, RunError> {
        let n = self.world.advance(dt);
        self.end_step(n)
    }

    /// Counts a step of `n` sub-steps just done; a non-finite state is an error.
    pub(crate) fn end_step(&mut self, n: u32) -> Result<u32, RunError> {
        self.steps += 1;
        match breakdown(&self.world) {
            Some(reason) => Err(RunError::Diverged { time: self.world.time, reason, out: self.out.clone() }),
            None => Ok(n),
        }
    }

    pub fn write_frame(&mut self) -> Result<(), RunError> {
        Ok(self.vtk.write_frame(&self.world)?)
    }

    /// Writes the last frame (unless one was written at this time) and `summary.json` (status:
    /// `rest`, `max_time` or the failure).
    pub fn finalize(&mut self, status: String) -> Result<Summary, RunError> {
        let collapse_seconds = self.started.elapsed().as_secs_f64();
        if self.vtk.last_time() != Some(self.world.time) {
            self.vtk.write_frame(&self.world)?;
        }
        let mut summary = summarise(&self.loaded, &self.world, &self.initial, status, self.steps, self.preparation_seconds, collapse_seconds);
        summary.preparation = self.stages.clone();
        summary.session = self.session;
        summary.set_mobility(&Mobility::measure(&self.world, self.r_i, link_gap(&self.world)));
        let text = serde_json::to_string_pretty(&summary).expect("a summary always serialises");
        write_file(&self.out.join("summary.json"), text.as_bytes())?;
        Ok(summary)
    }
}

/// Runs a dry scene to rest (or to `time.max_time`) and returns its summary.
pub fn run(loaded: &LoadedScene, options: &RunOptions) -> Result<Summary, RunError> {
    let mut p = Participant::initialize(loaded, &options.out, &options.out, options.quiet)?;
    let scene = &loaded.scene;
    let bar = collapse_bar(options.quiet, scene.time.max_time);
    let criterion = scene.time.rest_criterion();
    let start = Instant::now();
    let mut next_frame = scene.output.interval;
    let outcome = loop {
        if let Err(e) = p.advance(criterion.dt) {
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
    let summary = p.finalize(status)?;
    outcome.map(|_| summary)
}

/// Two grains belong to one deposit when their disks are closer than 5% of the smallest radius.
fn link_gap(world: &World) -> f64 {
    0.05 * world.disks.min_radius()
}

/// The gate is taken out at once (lift velocity 0) or lifted at the given velocity.
fn open_gate(world: &mut World, gate: usize, lift_velocity: f64) {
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
struct Initial {
    orientation: OrientationHistogram,
    height: f64,
    area_fraction: f64,
}

fn snapshot(world: &World, r_i: f64, bin: f64) -> Initial {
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

fn summarise(loaded: &LoadedScene, world: &World, initial: &Initial, status: String, steps: u64, preparation: f64, collapse: f64) -> Summary {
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

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    write_atomic(path, bytes).map_err(|source| RunError::Io { path: path.to_path_buf(), source })
}

fn spinner(quiet: bool) -> ProgressBar {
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
