//! A whole fluid-only run of a scene: set up the solver, step it to the end time (or to the
//! steady state), write VTU frames and `summary.json`, with a progress bar.

use crate::output::summary::{MeshFigures, SteadyFigures, StepMaxima, Summary, WallSeconds};
use crate::output::vtk::{VtkError, VtkSeries};
use crate::output::write_atomic;
use crate::scene::{LoadedScene, NewtonMode, SceneError};
use crate::solver::{Fluid, FluidError, StepReport};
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
    /// The run broke down part-way; the frames written so far and `summary.json` are valid.
    #[error("run failed at t = {time} s: {reason} (outputs so far are in {out})", out = .out.display())]
    Failed { time: f64, reason: String, out: PathBuf },
}

/// Why the stepping loop stopped early.
#[derive(Debug, thiserror::Error)]
enum Breakdown {
    #[error(transparent)]
    Fluid(#[from] FluidError),
    #[error(transparent)]
    Vtk(#[from] VtkError),
}

/// Runs a fluid scene and returns its summary. `summary.json` is written whether the run
/// succeeds or fails part-way (status `failed: …`).
pub fn run(loaded: &LoadedScene, options: &RunOptions) -> Result<Summary, RunError> {
    let start = Instant::now();
    // An unsteady run steps by its scene's time.dt (`None`: a steady run).
    let step = (!loaded.scene.time.steady).then(|| loaded.scene.time_step(&loaded.label)).transpose()?;
    let mut fluid = loaded.build()?;
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|source| RunError::Io { path: out.clone(), source })?;
    write_file(&out.join("scene.toml"), loaded.resolved_toml().as_bytes())?;
    let mesh = MeshFigures::of(&fluid);
    let mut vtk = VtkSeries::create(out)?;
    vtk.write_frame(&fluid)?;

    let mut tally = Tally::default();
    let one = loaded.scene.newton.iterations == NewtonMode::One;
    let mut steady = None;
    let outcome = match step {
        None => {
            let result = run_steady(loaded, &mut fluid, &mut tally, options.quiet);
            if let Ok(figures) = &result {
                steady = Some(*figures);
            }
            result.map(|f| if f.reached { "steady" } else { "max_steps" })
        }
        Some(dt) => run_unsteady(loaded, dt, &mut fluid, &mut vtk, &mut tally, one, options.quiet).map(|()| "completed"),
    };
    let status = match &outcome {
        Ok(status) => status.to_string(),
        Err(e) => format!("failed: {e}"),
    };
    let mut frame_error = None;
    if outcome.is_ok() && vtk.last_time() != Some(fluid.time) {
        frame_error = vtk.write_frame(&fluid).err();
    }
    let summary = summarise(loaded, &fluid, &tally, mesh, status, vtk.frames(), start, steady);
    let text = serde_json::to_string_pretty(&summary).expect("a summary always serialises");
    write_file(&out.join("summary.json"), text.as_bytes())?;
    if let Some(e) = frame_error {
        return Err(e.into());
    }
    match outcome {
        Ok(_) => Ok(summary),
        Err(e) => Err(RunError::Failed { time: fluid.time, reason: e.to_string(), out: out.clone() }),
    }
}

/// The summary of a run of `fluid` started at `start`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn summarise(loaded: &LoadedScene, fluid: &Fluid, tally: &Tally, mesh: MeshFigures, status: String, frames: usize, start: Instant, steady: Option<SteadyFigures>) -> Summary {
    Summary {
        scene: loaded.name().to_string(),
        status,
        mesh,
        simulated_time: fluid.time,
        steps: fluid.steps,
        newton_iterations: tally.newton_iterations,
        jacobians: tally.jacobians,
        unconverged_steps: tally.unconverged,
        final_residual: tally.last.final_residual,
        max_velocity: (0..fluid.mesh.nodes.len()).map(|m| speed(fluid.velocity(m))).fold(0.0, f64::max),
        per_step_max: tally.max,
        frames,
        wall_seconds: WallSeconds { assembly: tally.assembly, linear_solve: tally.solve, total: start.elapsed().as_secs_f64() },
        steady,
        session: None,
    }
}

/// Work and extremes of the steps so far.
#[derive(Default)]
pub(crate) struct Tally {
    newton_iterations: u64,
    jacobians: u64,
    pub(crate) unconverged: u64,
    assembly: f64,
    solve: f64,
    last: StepReport,
    max: StepMaxima,
}

impl Tally {
    pub(crate) fn add(&mut self, r: &StepReport) {
        self.newton_iterations += r.newton_iterations as u64;
        self.jacobians += r.jacobians as u64;
        self.assembly += r.assembly_seconds;
        self.solve += r.factorisation_seconds + r.solve_seconds;
        self.last = *r;
        let m = &mut self.max;
        m.newton_iterations = m.newton_iterations.max(r.newton_iterations);
        m.initial_residual = m.initial_residual.max(r.initial_residual);
        m.final_residual = m.final_residual.max(r.final_residual);
        m.assembly_seconds = m.assembly_seconds.max(r.assembly_seconds);
        m.linear_solve_seconds = m.linear_solve_seconds.max(r.factorisation_seconds + r.solve_seconds);
    }
}

/// Backward-Euler steps of `dt` (the scene's `time.dt`) to `time.end_time` (the last one
/// shortened to land on it), with a frame every `output.interval`.
fn run_unsteady(loaded: &LoadedScene, dt: f64, fluid: &mut Fluid, vtk: &mut VtkSeries, tally: &mut Tally, one: bool, quiet: bool) -> Result<(), Breakdown> {
    let end = loaded.scene.time.end_time.unwrap_or(0.0);
    let n_steps = ((end / dt) - 1e-9).ceil().max(1.0) as u64;
    let interval = loaded.scene.output.interval;
    let mut next_frame = interval;
    let bar = bar(quiet, n_steps, "unsteady");
    for k in 1..=n_steps {
        let h = if k == n_steps { end - fluid.time } else { dt };
        let report = fluid.advance(h)?;
        tally.add(&report);
        if !one && !report.converged {
            tally.unconverged += 1;
        }
        if interval > 0.0 && fluid.time >= next_frame - 1e-9 * dt {
            vtk.write_frame(fluid)?;
            while next_frame <= fluid.time + 1e-9 * dt {
                next_frame += interval;
            }
        }
        bar.set_position(k);
        bar.set_message(format!("t = {:.4} s, residual {:.2e}, {} Newton iteration(s)", fluid.time, report.final_residual, report.newton_iterations));
    }
    bar.finish_and_clear();
    Ok(())
}

/// Pseudo-transient continuation to the steady state ([`Fluid::solve_steady_with`]) with the
/// progress bar and the tallies.
fn run_steady(loaded: &LoadedScene, fluid: &mut Fluid, tally: &mut Tally, quiet: bool) -> Result<SteadyFigures, Breakdown> {
    let t = &loaded.scene.time;
    let bar = bar(quiet, t.max_steps as u64, "steady");
    let outcome = fluid.solve_steady_with(t.initial_dt, t.max_dt, t.steady_tolerance, t.max_steps, |s| {
        if let Some(report) = s.report {
            tally.add(report);
        }
        bar.set_position(s.step as u64);
        match (s.change, s.report) {
            (Some(change), Some(report)) => bar.set_message(format!(
                "dt = {:.3e} s, change {change:.2e}, residual {:.2e}, {} Newton iteration(s)",
                s.dt, report.final_residual, report.newton_iterations
            )),
            _ => bar.set_message(format!("step redone with dt = {:.3e} s", 0.5 * s.dt)),
        }
    });
    bar.finish_and_clear();
    let o = outcome?;
    Ok(SteadyFigures { reached: o.reached, steps: o.steps, rejected_steps: o.rejected_steps, last_dt: o.last_dt, last_change: o.last_change })
}

fn speed(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    write_atomic(path, bytes).map_err(|source| RunError::Io { path: path.to_path_buf(), source })
}

fn bar(quiet: bool, len: u64, label: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(ProgressStyle::with_template(&format!("{label} [{{elapsed_precise}}] {{bar:30}} step {{pos}}/{{len}}, {{msg}}")).expect("valid template"));
    bar
}

/// The headline figures of a run, for the terminal.
pub fn print_summary(s: &Summary) {
    match &s.steady {
        Some(st) => println!("{}: {} after {} pseudo-time steps ({} redone), change {:.2e}", s.scene, s.status, st.steps, st.rejected_steps, st.last_change),
        None => println!("{}: {} at t = {} s after {} steps", s.scene, s.status, s.simulated_time, s.steps),
    }
    let m = &s.mesh;
    println!("  mesh: {} nodes, {} triangles, {} unknowns, {} non-zeros", m.nodes, m.triangles, m.unknowns, m.nonzeros);
    println!(
        "  Newton: {} iterations (at most {} per step), final residual {:.2e}, {} unconverged step(s); max|v| = {:.4} m/s",
        s.newton_iterations, s.per_step_max.newton_iterations, s.final_residual, s.unconverged_steps, s.max_velocity
    );
    let w = &s.wall_seconds;
    println!("  wall time: assembly {:.2} s, linear solve {:.2} s, total {:.2} s; {} frame(s)", w.assembly, w.linear_solve, w.total, s.frames);
}
