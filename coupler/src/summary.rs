//! `DIR/summary.json` of a coupled run: the coupler's own figures, the solvers' summaries
//! (`DIR/granular/summary.json`, `DIR/fluid/summary.json`) and, on request, the dry run of the
//! same grains for comparison.

use crate::drive::Outcome;
use crate::scene::CoupledScene;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

#[derive(Clone, Debug, Serialize)]
pub struct CoupledSummary {
    pub scene: String,
    pub run: String,
    /// `rest`, `max_time`, or `failed: <reason>`.
    pub status: String,
    pub immersed: bool,
    pub steps: u64,
    pub simulated_time: f64,
    /// Mobility of the deposit (from the granular summary).
    #[serde(rename = "R_star")]
    pub r_star: Option<f64>,
    pub coupling: CouplingFigures,
    pub wall_seconds: Wall,
    /// Where a coupled step's time goes, when the solvers report their session timing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critical_path_ms_per_step: Option<CriticalPath>,
    /// The CPUs of the launched solvers and of the coupler (`coupler run --placement shared`);
    /// absent when the kernel placed them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub placement: Option<crate::placement::Cores>,
    pub granular: Option<Value>,
    pub fluid: Option<Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dry: Option<DryComparison>,
}

#[derive(Clone, Debug, Serialize)]
pub struct CouplingFigures {
    pub dt: f64,
    pub predictor_corrector: bool,
    pub alpha: f64,
    pub volume_scale: f64,
    pub granular_substeps: u64,
    pub unconverged_substeps: u64,
}

/// Wall seconds of the run, and summed over the steps: fluid (its two solves with the
/// predictor–corrector) and grains (their prediction and final advance), as split in
/// [`crate::drive::Outcome`]; mean per step (ms).
#[derive(Clone, Debug, Serialize)]
pub struct Wall {
    pub total: f64,
    pub fluid: f64,
    pub grains: f64,
    pub mean_step_ms: f64,
}

/// A coupled step's critical path, in ms per step: each solver's `busy` time (computing and
/// writing its messages, from its `summary.json` `"session"`), the coupler's turnaround (final
/// particles to the next STEP), and the rest of the step, `transport`: the hand-overs between
/// processes (wake-ups, reading messages). The solvers compute one after the other, so the
/// parts add up to `Wall::mean_step_ms`.
#[derive(Clone, Debug, Serialize)]
pub struct CriticalPath {
    pub fluid: f64,
    pub granular: f64,
    pub coupler: f64,
    pub transport: f64,
}

impl CriticalPath {
    fn of(granular: Option<&Value>, fluid: Option<&Value>, outcome: &Outcome, immersed: bool, mean_step_ms: f64) -> Option<Self> {
        let busy = |v: Option<&Value>| v.and_then(|v| v.pointer("/session/busy_seconds")).and_then(Value::as_f64);
        let steps = outcome.steps.max(1) as f64;
        let granular = 1e3 * busy(granular)? / steps;
        let fluid = if immersed { 1e3 * busy(fluid)? / steps } else { 0.0 };
        let coupler = 1e3 * outcome.turnaround_seconds / steps;
        Some(Self { fluid, granular, coupler, transport: mean_step_ms - fluid - granular - coupler })
    }
}

/// The same grains collapsing without fluid.
#[derive(Clone, Debug, Serialize)]
pub struct DryComparison {
    #[serde(rename = "R_star")]
    pub r_star: f64,
    /// R*_immersed / R*_dry.
    pub ratio: f64,
    pub out: String,
}

fn read_json(path: &Path) -> Option<Value> {
    std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok())
}

impl CoupledSummary {
    /// Gathers the figures of a run into `out` that ended with `status`.
    pub fn gather(scene: &CoupledScene, out: &Path, outcome: &Outcome, status: String) -> Self {
        let granular = read_json(&out.join("granular").join("summary.json"));
        let r_star = granular.as_ref().and_then(|g| g.get("R_star")).and_then(Value::as_f64);
        let c = &scene.coupling;
        let fluid = read_json(&out.join("fluid").join("summary.json"));
        let mean_step_ms = 1e3 * (outcome.fluid_seconds + outcome.grain_seconds) / (outcome.steps.max(1) as f64);
        let critical_path_ms_per_step = CriticalPath::of(granular.as_ref(), fluid.as_ref(), outcome, scene.is_immersed(), mean_step_ms);
        Self {
            scene: scene.name.clone(),
            run: outcome.run.clone(),
            status,
            immersed: scene.is_immersed(),
            steps: outcome.steps,
            simulated_time: outcome.time,
            r_star,
            coupling: CouplingFigures {
                dt: c.dt,
                predictor_corrector: c.predictor_corrector && scene.is_immersed(),
                alpha: c.alpha,
                volume_scale: c.volume_scale,
                granular_substeps: outcome.substeps,
                unconverged_substeps: outcome.unconverged_substeps,
            },
            wall_seconds: Wall {
                total: outcome.wall_seconds,
                fluid: outcome.fluid_seconds,
                grains: outcome.grain_seconds,
                mean_step_ms,
            },
            critical_path_ms_per_step,
            placement: outcome.placement.clone(),
            granular,
            fluid,
            dry: None,
        }
    }

    pub fn write(&self, out: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a summary always serialises");
        schemas::files::write_atomic(&out.join("summary.json"), text.as_bytes())
    }

    /// The headline figures, for the terminal.
    pub fn print(&self) {
        let kind = if self.immersed { "immersed" } else { "dry" };
        println!("{} ({kind}): {} at t = {:.3} s after {} coupled steps", self.scene, self.status, self.simulated_time, self.steps);
        if let Some(r) = self.r_star {
            println!("  R* = {r:.3}");
        }
        if let Some(d) = &self.dry {
            println!("  dry run of the same column: R* = {:.3}; immersed / dry = {:.3} (outputs in {})", d.r_star, d.ratio, d.out);
        }
        let w = &self.wall_seconds;
        println!("  wall time {:.1} s: {:.2} ms per step ({:.1} s fluid, {:.1} s grains)", w.total, w.mean_step_ms, w.fluid, w.grains);
        if let Some(p) = &self.critical_path_ms_per_step {
            println!("  per step: fluid {:.2} ms, grains {:.2} ms, coupler {:.2} ms, transport {:.2} ms", p.fluid, p.granular, p.coupler, p.transport);
        }
    }
}
