//! The scene file's sections. Units are SI (m, s, kg/m³, rad). Defaults live here and are
//! documented, key by key, in `examples/reference.toml`.

use super::SceneError;
use crate::dynamics::SolverSettings;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name of the run (default: the scene file's stem); the default output is `out/<name>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Gravitational acceleration (m/s²).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 2],
    #[serde(default)]
    pub time: TimeSection,
    /// The contact solve's settings, read by the solver as they are written here.
    #[serde(default)]
    pub solver: SolverSettings,
    pub materials: Materials,
    #[serde(rename = "box")]
    pub domain: BoxSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub column: Option<Column>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub packing: Option<PackingSource>,
    #[serde(default)]
    pub gate: Gate,
    #[serde(default)]
    pub output: OutputSection,
}

fn default_gravity() -> [f64; 2] {
    [0.0, -9.81]
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeSection {
    /// Control step of a dry `granular run` (s): the interval at which the sub-step count is
    /// chosen and the stop criterion is checked. A coupled run steps by its STEP commands' dt
    /// (`[coupling] dt`) and never reads it; the column preparation has its own step
    /// (`column.preparation.dt`).
    pub dt: f64,
    /// Collapse stops at this simulated time at the latest (s).
    pub max_time: f64,
    /// Collapse stops earlier, once t ≥ min_time, when the kinetic energy per unit mass falls
    /// below `rest_energy` (J/kg).
    pub min_time: f64,
    pub rest_energy: f64,
    /// Sub-step rule: n_sub = max(min_substeps, ⌈v_max dt / (max_displacement r_min)⌉).
    pub min_substeps: u32,
    pub max_displacement: f64,
}

impl TimeSection {
    /// When a collapse stops: at rest after `min_time`, or at `max_time`, checked every `dt`.
    pub fn rest_criterion(&self) -> crate::pipeline::RestCriterion {
        crate::pipeline::RestCriterion { dt: self.dt, rest_energy: self.rest_energy, min_duration: self.min_time, max_duration: self.max_time }
    }
}

impl Default for TimeSection {
    fn default() -> Self {
        Self { dt: 1e-3, max_time: 5.0, min_time: 0.1, rest_energy: 1e-5, min_substeps: 1, max_displacement: 0.125 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Materials {
    /// Grain density (kg/m³).
    pub grain_density: f64,
    /// Coulomb coefficient between grains.
    pub grain_grain_friction: f64,
    /// Coulomb coefficient between grains and walls (floor, side walls, gate).
    pub grain_wall_friction: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSection {
    /// Floor from x = 0 to x = width, walls at x = 0 and x = width, of height `height` (m).
    pub width: f64,
    pub height: f64,
}

/// A column of grains to prepare against the left wall (docs/design.md §7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Column {
    /// Initial width R_i (m) and aspect ratio A = H/R_i.
    pub width: f64,
    pub aspect_ratio: f64,
    /// Disk diameter (m) and the relative half-width p of its uniform spread between grains:
    /// each grain draws d ∈ [d(1 − p), d(1 + p)].
    pub disk_diameter: f64,
    #[serde(default)]
    pub polydispersity: f64,
    /// Mix of grain lengths: grains of `disks` collinear disks in number fractions `fraction`.
    pub grains: Vec<GrainClass>,
    /// Initial orientation distribution N(mean, std) of the grain axis to the horizontal (rad).
    #[serde(default)]
    pub orientation: Orientation,
    /// Seed of the random draws (positions, sizes, orientations).
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub preparation: Preparation,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GrainClass {
    pub disks: u32,
    pub fraction: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Orientation {
    pub mean: f64,
    pub std: f64,
}

impl Default for Orientation {
    fn default() -> Self {
        // Wide enough to be close to isotropic over [−π/2, π/2).
        Self { mean: 0.0, std: 10.0 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Preparation {
    /// Area fraction of the random sequential addition (grains placed without overlap).
    pub loose_fraction: f64,
    /// Area fraction used to decide how many grains to drop: above the settled fraction, so that
    /// the grains above the target height H can be trimmed.
    pub fill_fraction: f64,
    /// Keep the drawn orientations during the fall (rotations released afterwards).
    pub freeze_rotations: bool,
    /// The fall ends once the kinetic energy per unit mass is below this (J/kg): the grains have
    /// landed. The later stages settle to `time.rest_energy`.
    pub fall_energy: f64,
    /// Each settling stage ends at rest (see `time.rest_energy`) or after this time (s).
    pub max_settle_time: f64,
    /// Control step of the settling stages (s), as `time.dt` is of a dry collapse: the interval
    /// at which the sub-step count is chosen and rest is checked. Its own key, so that a column
    /// prepares the same whatever step the collapse then takes, dry or coupled.
    pub dt: f64,
}

impl Default for Preparation {
    fn default() -> Self {
        Self { loose_fraction: 0.4, fill_fraction: 0.75, freeze_rotations: true, fall_energy: 1e-3, max_settle_time: 3.0, dt: 1e-3 }
    }
}

/// Initial grains read from a packing file (see `docs/packing.md`) instead of preparing a column.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackingSource {
    /// Path of the JSON packing, relative to the scene file.
    pub file: PathBuf,
    /// Initial column width R_i for R* (m); default: the right-most disk edge of the packing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
}

/// The gate holding the column at x = R_i, opened at t = 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gate {
    /// 0: removed at once; > 0: lifted at this velocity (m/s).
    pub lift_velocity: f64,
}

impl Default for Gate {
    fn default() -> Self {
        Self { lift_velocity: 0.0 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSection {
    /// Simulated time between VTK frames (s); 0 writes only the first and last frames.
    pub interval: f64,
    /// Orientation histogram bin width (rad).
    pub histogram_bin: f64,
}

impl Default for OutputSection {
    fn default() -> Self {
        Self { interval: 0.02, histogram_bin: 10f64.to_radians() }
    }
}

impl Scene {
    /// Parses TOML, naming the key path and the line of the first unknown, missing or ill-typed
    /// key, or of a syntax error.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SceneError> {
        schemas::files::parse_toml(text).map_err(|e| schemas::files::SceneFileError::parse(path, e).into())
    }

    /// Range checks; the first violation is reported.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let positive = |key: &str, v: f64| check(path, key, v, v > 0.0 && v.is_finite(), "a finite value > 0");
        let non_negative = |key: &str, v: f64| check(path, key, v, v >= 0.0 && v.is_finite(), "a finite value >= 0");
        let finite = |key: &str, v: f64| check(path, key, v, v.is_finite(), "a finite value");
        finite("gravity[0]", self.gravity[0])?;
        finite("gravity[1]", self.gravity[1])?;
        let t = &self.time;
        positive("time.dt", t.dt)?;
        positive("time.max_time", t.max_time)?;
        non_negative("time.min_time", t.min_time)?;
        positive("time.rest_energy", t.rest_energy)?;
        check(path, "time.max_displacement", t.max_displacement, t.max_displacement > 0.0 && t.max_displacement <= 1.0, "a fraction of the smallest radius in (0, 1]")?;
        check(path, "time.min_substeps", t.min_substeps, t.min_substeps >= 1, "an integer >= 1")?;
        let s = &self.solver;
        positive("solver.tolerance", s.tolerance)?;
        check(path, "solver.max_work_per_contact", s.max_work_per_contact, s.max_work_per_contact >= 1, "an integer >= 1")?;
        if let Some(alert) = s.alert_distance {
            positive("solver.alert_distance", alert)?;
        }
        check(path, "solver.max_halvings", s.max_halvings, s.max_halvings <= 20, "an integer <= 20")?;
        check(path, "solver.normal_residual", s.normal_residual, s.normal_residual > 0.0 && s.normal_residual <= 1.0, "a fraction of the velocity tolerance in (0, 1]")?;
        non_negative("solver.relative_residual", s.relative_residual)?;
        let m = &self.materials;
        positive("materials.grain_density", m.grain_density)?;
        non_negative("materials.grain_grain_friction", m.grain_grain_friction)?;
        non_negative("materials.grain_wall_friction", m.grain_wall_friction)?;
        positive("box.width", self.domain.width)?;
        positive("box.height", self.domain.height)?;
        non_negative("gate.lift_velocity", self.gate.lift_velocity)?;
        non_negative("output.interval", self.output.interval)?;
        check(path, "output.histogram_bin", self.output.histogram_bin, self.output.histogram_bin > 0.0 && self.output.histogram_bin <= std::f64::consts::PI, "a bin width in (0, π] rad")?;
        match (&self.column, &self.packing) {
            (Some(c), None) => c.validate(path, &self.domain),
            (None, Some(p)) => p.width.map_or(Ok(()), |w| positive("packing.width", w)),
            (Some(_), Some(_)) => Err(SceneError::invalid(path, "column", "either a [column] or a [packing] section, not both", "both")),
            (None, None) => Err(SceneError::invalid(path, "column", "a [column] section or a [packing] section", "neither")),
        }
    }
}

impl Column {
    fn validate(&self, path: &Path, domain: &BoxSection) -> Result<(), SceneError> {
        let positive = |key: &str, v: f64| check(path, key, v, v > 0.0 && v.is_finite(), "a finite value > 0");
        positive("column.width", self.width)?;
        positive("column.aspect_ratio", self.aspect_ratio)?;
        positive("column.disk_diameter", self.disk_diameter)?;
        check(path, "column.polydispersity", self.polydispersity, (0.0..0.5).contains(&self.polydispersity), "a relative half-width in [0, 0.5)")?;
        check(path, "column.grains", self.grains.len(), !self.grains.is_empty(), "at least one grain class")?;
        for (i, g) in self.grains.iter().enumerate() {
            check(path, &format!("column.grains[{i}].disks"), g.disks, (1..=64).contains(&g.disks), "a number of disks in 1..=64")?;
            check(path, &format!("column.grains[{i}].fraction"), g.fraction, g.fraction > 0.0 && g.fraction <= 1.0, "a number fraction in (0, 1]")?;
        }
        let total: f64 = self.grains.iter().map(|g| g.fraction).sum();
        check(path, "column.grains", total, (total - 1.0).abs() < 1e-9, "fractions summing to 1")?;
        check(path, "column.orientation.mean", self.orientation.mean, self.orientation.mean.is_finite(), "a finite angle (rad)")?;
        check(path, "column.orientation.std", self.orientation.std, self.orientation.std >= 0.0 && self.orientation.std.is_finite(), "a finite value >= 0 (rad)")?;
        let p = &self.preparation;
        check(path, "column.preparation.loose_fraction", p.loose_fraction, p.loose_fraction > 0.0 && p.loose_fraction <= 0.55, "an area fraction in (0, 0.55] reachable by random sequential addition")?;
        check(path, "column.preparation.fill_fraction", p.fill_fraction, p.fill_fraction > 0.0 && p.fill_fraction < 0.91, "an area fraction in (0, 0.91)")?;
        positive("column.preparation.max_settle_time", p.max_settle_time)?;
        positive("column.preparation.fall_energy", p.fall_energy)?;
        positive("column.preparation.dt", p.dt)?;
        let longest = self.grains.iter().map(|g| g.disks).max().unwrap_or(1) as f64 * self.disk_diameter * (1.0 + self.polydispersity);
        check(path, "column.width", self.width, self.width >= 2.0 * longest, &format!("a width of at least two grain lengths ({:.4} m)", 2.0 * longest) as &str)?;
        check(path, "column.width", self.width, self.width < domain.width, &format!("a column narrower than the box (box.width = {} m)", domain.width) as &str)?;
        let height = self.width * self.aspect_ratio;
        check(path, "column.aspect_ratio", self.aspect_ratio, height <= domain.height, &format!("a column height A·R_i within the box height {} m (A·R_i = {height} m)", domain.height) as &str)
    }
}

fn check<T: std::fmt::Display>(path: &Path, key: &str, value: T, ok: bool, expected: &str) -> Result<(), SceneError> {
    if ok {
        Ok(())
    } else {
        Err(SceneError::invalid(path, key, expected, value))
    }
}
