//! `summary.json`: the figures of a run.

use crate::measure::{Mobility, OrientationHistogram};
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scene: String,
    /// `"rest"`, `"max_time"`, or `"failed: <reason>"`.
    pub status: String,
    pub n_grains: usize,
    pub n_disks: usize,
    /// Initial column width R_i, final run-out R_f (m) and mobility R* = (R_f − R_i)/R_i.
    #[serde(rename = "R_i")]
    pub r_i: f64,
    #[serde(rename = "R_f")]
    pub r_f: f64,
    #[serde(rename = "R_star")]
    pub r_star: f64,
    /// Highest disk edge of the deposit (m), and of the column at t = 0.
    pub final_height: f64,
    pub initial_height: f64,
    /// Grains in the largest connected cluster (the deposit; ejected grains excluded).
    pub deposit_grains: usize,
    /// Grain area over R_i × initial height at t = 0.
    pub initial_area_fraction: f64,
    /// Simulated collapse time (s), control steps and accepted sub-steps.
    pub simulated_time: f64,
    pub steps: u64,
    pub sub_steps: u64,
    pub wall_seconds: WallSeconds,
    /// Settling stages of the column preparation (empty for a packing read from a file).
    pub preparation: Vec<crate::scene::PreparationStage>,
    pub solver: SolverFigures,
    pub orientation: Orientations,
    /// Coupled runs only: where the session's time went (computing, notifying, waiting).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub session: Option<schemas::timing::Timing>,
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct WallSeconds {
    pub preparation: f64,
    pub collapse: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SolverFigures {
    pub method: String,
    pub tolerance: f64,
    /// Local contact solves over the collapse (Gauss–Seidel work).
    pub local_solves: u64,
    /// Sub-steps redone as half steps, and sub-steps left unconverged at the smallest step.
    pub retried_sub_steps: u64,
    pub unconverged_sub_steps: u64,
    /// Largest interpenetration seen (m).
    pub max_penetration: f64,
    pub broad_phase_rebuilds: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Orientations {
    pub initial: OrientationHistogram,
    #[serde(rename = "final")]
    pub last: OrientationHistogram,
}

impl Summary {
    pub(crate) fn set_mobility(&mut self, m: &Mobility) {
        self.r_i = m.r_i;
        self.r_f = m.r_f;
        self.r_star = m.r_star;
        self.final_height = m.height;
        self.deposit_grains = m.cluster_grains;
    }
}
