//! `summary.json`: the figures of a fluid run.

use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scene: String,
    /// `"completed"` (unsteady, end time reached), `"steady"` (steady state reached),
    /// `"max_steps"` (steady run stopped at `time.max_steps` without reaching it), or
    /// `"failed: <reason>"`.
    pub status: String,
    pub mesh: MeshFigures,
    /// Simulated (for steady runs: pseudo-) time reached (s).
    pub simulated_time: f64,
    /// Accepted time steps.
    pub steps: u64,
    /// Newton iterations over the run, redone steps included.
    pub newton_iterations: u64,
    /// Of them, the iterations that formed and factorised a fresh Jacobian (all of them unless
    /// `newton.jacobian_reuse` > 0).
    pub jacobians: u64,
    /// Steps whose Newton iteration stopped at `newton.max_iterations` without reaching the
    /// tolerance (`iterations = "converge"` only; the run goes on).
    pub unconverged_steps: u64,
    /// ‖R‖₂ after the last Newton update of the last step.
    pub final_residual: f64,
    /// Largest superficial speed max|v| of the final state (m/s).
    pub max_velocity: f64,
    /// Largest values over the steps.
    pub per_step_max: StepMaxima,
    /// VTU frames written.
    pub frames: usize,
    pub wall_seconds: WallSeconds,
    /// Steady runs only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady: Option<SteadyFigures>,
    /// Coupled runs only: where the session's time went (computing, notifying, waiting).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub session: Option<schemas::timing::Timing>,
}

impl MeshFigures {
    pub fn of(fluid: &crate::solver::Fluid) -> Self {
        Self { nodes: fluid.mesh.nodes.len(), triangles: fluid.mesh.triangles.len(), unknowns: fluid.unknowns(), nonzeros: fluid.nonzeros() }
    }
}

#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MeshFigures {
    pub nodes: usize,
    pub triangles: usize,
    /// Unknowns (v_x, v_y, p per node) and non-zeros of the Jacobian's pattern.
    pub unknowns: usize,
    pub nonzeros: usize,
}

#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StepMaxima {
    pub newton_iterations: usize,
    /// ‖R‖₂ at the start and at the end of a step.
    pub initial_residual: f64,
    pub final_residual: f64,
    pub assembly_seconds: f64,
    pub linear_solve_seconds: f64,
}

#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct WallSeconds {
    /// Residual and Jacobian assembly, linear solves (sparse LU factorisation and triangular
    /// solves), and the whole run (set-up and output included).
    pub assembly: f64,
    pub linear_solve: f64,
    pub total: f64,
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct SteadyFigures {
    /// Whether the steady criterion was met.
    pub reached: bool,
    /// Pseudo-time steps taken (accepted and redone), and of them redone with a halved step.
    pub steps: usize,
    pub rejected_steps: usize,
    /// Last pseudo-time step (s) and max|Δv| / max|v| over the last accepted step.
    pub last_dt: f64,
    pub last_change: f64,
}
