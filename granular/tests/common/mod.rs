//! Shared set-up of the granular integration tests.

use granular::dynamics::SolverSettings;
use granular::pipeline::WorldSettings;

/// World settings with `solver` and `alert_distance` and the scenes' step control: at most 4
/// halvings of a sub-step, no point moving more than 1/8 of the smallest radius per sub-step, at
/// least one sub-step per advance.
pub fn world_settings(solver: SolverSettings, alert_distance: f64) -> WorldSettings {
    WorldSettings { solver, alert_distance, max_halvings: 4, max_displacement_fraction: 0.125, min_substeps: 1 }
}
