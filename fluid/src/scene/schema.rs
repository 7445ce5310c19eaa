//! The fluid scene file's sections. Units are SI (m, s, kg/m³, Pa, Pa·s). Defaults live here and
//! are documented, key by key, in `examples/fluid_reference.toml`.

use super::SceneError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Largest structured mesh accepted, in cells (nx × ny): about 6 million unknowns.
pub const MAX_RECTANGLE_CELLS: usize = 1_000_000;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name of the run (default: the scene file's stem); the default output is `out/<name>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Gravitational acceleration (m/s²).
    #[serde(default)]
    pub gravity: [f64; 2],
    /// Condition of the mesh boundaries that no `[[boundary]]` entry names; without it, every
    /// boundary must be named.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub default_boundary: Option<DefaultBoundary>,
    pub fluid: FluidSection,
    pub mesh: MeshSection,
    /// Conditions on the named boundaries of the mesh, applied in order.
    #[serde(default, rename = "boundary")]
    pub boundaries: Vec<Boundary>,
    #[serde(default)]
    pub porosity: PorositySection,
    pub time: TimeSection,
    #[serde(default)]
    pub newton: NewtonSection,
    #[serde(default)]
    pub output: OutputSection,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidSection {
    /// Density ρ (kg/m³).
    pub density: f64,
    /// Dynamic viscosity η (Pa·s).
    pub viscosity: f64,
    /// Navier–Stokes (true) or Stokes (false).
    #[serde(default = "yes")]
    pub advection: bool,
}

fn yes() -> bool {
    true
}

/// Exactly one of a structured rectangle or a gmsh file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSection {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rectangle: Option<Rectangle>,
    /// gmsh MSH 4.1 file, relative to the scene file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
}

/// [origin_x, origin_x + width] × [origin_y, origin_y + height] in nx × ny cells of two triangles;
/// boundaries Left, Right, Bottom, Top.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rectangle {
    #[serde(default)]
    pub origin: [f64; 2],
    pub width: f64,
    pub height: f64,
    pub nx: usize,
    pub ny: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DefaultBoundary {
    NoSlip,
    Slip,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryType {
    /// Prescribed velocity `value` (m/s).
    Velocity,
    /// Zero velocity.
    NoSlip,
    /// Parabolic inflow of peak `max_velocity` (m/s) along the inward normal.
    Parabolic,
    /// Zero normal velocity, free tangential velocity.
    Slip,
    /// Prescribed pressure `pressure` (Pa), traction-free otherwise.
    Open,
}

impl BoundaryType {
    fn label(self) -> &'static str {
        match self {
            Self::Velocity => "velocity",
            Self::NoSlip => "no_slip",
            Self::Parabolic => "parabolic",
            Self::Slip => "slip",
            Self::Open => "open",
        }
    }
}

/// One `[[boundary]]` entry: the boundary's name in the mesh, the type of condition and the
/// parameter that type takes (and no other).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Boundary {
    pub name: String,
    #[serde(rename = "type")]
    pub kind: BoundaryType,
    /// Velocity (m/s) of a `velocity` boundary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<[f64; 2]>,
    /// Peak velocity (m/s) of a `parabolic` boundary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_velocity: Option<f64>,
    /// Pressure (Pa) of an `open` boundary; default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pressure: Option<f64>,
    /// Backflow stabilisation coefficient β ≥ 0 of an `open` boundary; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backflow: Option<f64>,
}

/// β of an open boundary that does not give one: FEBio's default; ≥ ½ makes the boundary
/// energy-stable ([`crate::element`]).
pub const DEFAULT_BACKFLOW: f64 = 1.0;

/// Initial (and, in a fluid-only run, constant) porosity φ: a uniform `value` or one value per
/// node from `file`, then the `regions` painted over it in order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PorositySection {
    /// Uniform porosity; default 1 (no grains) unless `file` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// Text file of one porosity per node, relative to the scene file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub regions: Vec<Region>,
}

/// Nodes with x in [x[0], x[1]] and y in [y[0], y[1]] (bounds included) take `value`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub value: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeSection {
    /// Solve for the steady state (pseudo-transient continuation) instead of a time history.
    #[serde(default)]
    pub steady: bool,
    /// Unsteady runs: time step (s), required by `fluid run` and absent from the scene of a coupled
    /// fluid, which steps by its STEP commands' dt; and end time (s), required.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_time: Option<f64>,
    /// Steady runs: stop when max|Δv| over a pseudo-time step ≤ steady_tolerance · max|v|.
    #[serde(default = "default_steady_tolerance")]
    pub steady_tolerance: f64,
    /// Steady runs: first pseudo-time step (s), doubled after each converged step up to `max_dt`,
    /// halved after a failed one.
    #[serde(default = "default_initial_dt")]
    pub initial_dt: f64,
    #[serde(default = "default_max_dt")]
    pub max_dt: f64,
    /// Steady runs: pseudo-time steps (accepted or redone) before giving up.
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
}

fn default_steady_tolerance() -> f64 {
    1e-8
}
fn default_initial_dt() -> f64 {
    0.1
}
fn default_max_dt() -> f64 {
    1e6
}
fn default_max_steps() -> usize {
    500
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NewtonMode {
    /// One Newton iteration per time step (linearised scheme).
    One,
    /// Iterate to the tolerance.
    Converge,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NewtonSection {
    pub iterations: NewtonMode,
    /// Converged when ‖R‖₂ ≤ tolerance · ‖R₀‖₂ (R₀: residual at the start of the step) …
    pub tolerance: f64,
    /// … or ‖R‖₂ ≤ absolute_tolerance.
    pub absolute_tolerance: f64,
    /// Newton iterations per step at most (`converge` only).
    pub max_iterations: usize,
    /// Modified Newton (`converge` only): keep a factorised Jacobian while each update with it
    /// reduces ‖R‖₂ by at least this factor; 0: a fresh Jacobian every iteration
    /// ([`crate::solver::NewtonSettings`]).
    pub jacobian_reuse: f64,
}

/// Default of `newton.jacobian_reuse`.
pub const DEFAULT_JACOBIAN_REUSE: f64 = 0.05;

/// Default of `newton.tolerance`: tight enough that the error it leaves in the drag and in the
/// pressure force −V∇p on the grains stays far below the grains' own contact-solve tolerance (1 %
/// of their rms velocity, `granular::dynamics::solver::RELATIVE_RESIDUAL`), and no tighter: the
/// modified Newton iteration contracts the residual by orders of magnitude per iteration, so a
/// tighter tolerance costs whole extra iterations for an error the grains cannot feel.
pub const DEFAULT_NEWTON_TOLERANCE: f64 = 1e-5;

impl Default for NewtonSection {
    fn default() -> Self {
        Self { iterations: NewtonMode::Converge, tolerance: DEFAULT_NEWTON_TOLERANCE, absolute_tolerance: 1e-12, max_iterations: 20, jacobian_reuse: DEFAULT_JACOBIAN_REUSE }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSection {
    /// Simulated time between VTU frames (s); 0: first and last frames only. Steady runs always
    /// write the first (at rest) and last (steady) frames only.
    pub interval: f64,
}

impl Default for OutputSection {
    fn default() -> Self {
        Self { interval: 0.0 }
    }
}

impl Scene {
    /// Parses TOML, naming the key path and the line of the first unknown, missing or ill-typed
    /// key, or of a syntax error.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SceneError> {
        schemas::files::parse_toml(text).map_err(|e| schemas::files::SceneFileError::parse(path, e).into())
    }

    /// Fills the defaults that depend on other keys, so that the resolved scene states them:
    /// `porosity.value = 1` without a porosity file, `pressure = 0` and `backflow` =
    /// [`DEFAULT_BACKFLOW`] on open boundaries.
    pub fn fill_defaults(&mut self) {
        if self.porosity.value.is_none() && self.porosity.file.is_none() {
            self.porosity.value = Some(1.0);
        }
        for b in &mut self.boundaries {
            if b.kind == BoundaryType::Open {
                b.pressure.get_or_insert(0.0);
                b.backflow.get_or_insert(DEFAULT_BACKFLOW);
            }
        }
    }

    /// The time step of a standalone unsteady run, `time.dt`: a scene without one can only be
    /// stepped by a coupler.
    pub fn time_step(&self, path: &Path) -> Result<f64, SceneError> {
        self.time.dt.ok_or_else(|| SceneError::invalid(path, "time.dt", "a time step (s) > 0: required by `fluid run` unless time.steady = true (only a coupled fluid, stepped by the coupler's dt, goes without)", "nothing"))
    }

    /// Range checks and keys that must (not) go together; the first violation is reported.
    /// Checks that need the mesh (boundary names, porosity file) are made when the scene is built.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let positive = |key: &str, v: f64| check(path, key, v, v > 0.0 && v.is_finite(), "a finite value > 0");
        let non_negative = |key: &str, v: f64| check(path, key, v, v >= 0.0 && v.is_finite(), "a finite value >= 0");
        let finite = |key: &str, v: f64| check(path, key, v, v.is_finite(), "a finite value");
        let porosity = |key: &str, v: f64| check(path, key, v, v > 0.0 && v <= 1.0, "a porosity in (0, 1]");
        if let Some(name) = &self.name {
            check(path, "name", format!("{name:?}"), valid_name(name), "a non-empty name without '/', '\\' or control characters, other than \".\" and \"..\"")?;
        }
        finite("gravity[0]", self.gravity[0])?;
        finite("gravity[1]", self.gravity[1])?;
        positive("fluid.density", self.fluid.density)?;
        positive("fluid.viscosity", self.fluid.viscosity)?;

        let m = &self.mesh;
        match (&m.rectangle, &m.file) {
            (Some(r), None) => {
                finite("mesh.rectangle.origin[0]", r.origin[0])?;
                finite("mesh.rectangle.origin[1]", r.origin[1])?;
                positive("mesh.rectangle.width", r.width)?;
                positive("mesh.rectangle.height", r.height)?;
                check(path, "mesh.rectangle.nx", r.nx, r.nx >= 1, "an integer >= 1")?;
                check(path, "mesh.rectangle.ny", r.ny, r.ny >= 1, "an integer >= 1")?;
                let cells = r.nx.saturating_mul(r.ny);
                check(path, "mesh.rectangle", format!("nx × ny = {cells}"), cells <= MAX_RECTANGLE_CELLS, &format!("at most {MAX_RECTANGLE_CELLS} cells (nx × ny)"))?;
            }
            (None, Some(file)) => check(path, "mesh.file", format!("{:?}", file.display().to_string()), !file.as_os_str().is_empty(), "the path of a gmsh MSH 4.1 file")?,
            (Some(_), Some(_)) => return Err(SceneError::invalid(path, "mesh", "either `rectangle` or `file`, not both", "both")),
            (None, None) => return Err(SceneError::invalid(path, "mesh", "`rectangle = { width, height, nx, ny }` or `file = \"mesh.msh\"`", "neither")),
        }

        for (i, b) in self.boundaries.iter().enumerate() {
            b.validate(path, i)?;
            if let Some(j) = self.boundaries[..i].iter().position(|a| a.name == b.name) {
                return Err(SceneError::invalid(path, &format!("boundary[{i}].name"), format!("one entry per boundary (boundary[{j}] already names it)"), format!("{:?}", b.name)));
            }
        }

        let p = &self.porosity;
        if let Some(v) = p.value {
            porosity("porosity.value", v)?;
        }
        if let (Some(_), Some(_)) = (p.value, &p.file) {
            return Err(SceneError::invalid(path, "porosity", "either a uniform `value` or a `file`, not both", "both"));
        }
        for (i, r) in p.regions.iter().enumerate() {
            let key = |k: &str| format!("porosity.regions[{i}].{k}");
            for (axis, bounds) in [("x", r.x), ("y", r.y)] {
                finite(&format!("{}[0]", key(axis)), bounds[0])?;
                finite(&format!("{}[1]", key(axis)), bounds[1])?;
                check(path, &key(axis), format!("[{}, {}]", bounds[0], bounds[1]), bounds[0] <= bounds[1], "an interval [min, max] with min <= max")?;
            }
            porosity(&key("value"), r.value)?;
        }

        let t = &self.time;
        if t.steady {
            for (key, given) in [("time.dt", t.dt), ("time.end_time", t.end_time)] {
                if let Some(v) = given {
                    return Err(SceneError::invalid(path, key, "no time.dt or time.end_time in a steady run (its pseudo-time step is set by time.initial_dt and time.max_dt)", v));
                }
            }
            positive("time.steady_tolerance", t.steady_tolerance)?;
            positive("time.initial_dt", t.initial_dt)?;
            positive("time.max_dt", t.max_dt)?;
            check(path, "time.max_dt", t.max_dt, t.max_dt >= t.initial_dt, &format!("a value >= time.initial_dt = {}", t.initial_dt))?;
            check(path, "time.max_steps", t.max_steps, t.max_steps >= 1, "an integer >= 1")?;
            if self.newton.iterations == NewtonMode::One {
                return Err(SceneError::invalid(
                    path,
                    "newton.iterations",
                    "\"converge\" in a steady run (a pseudo-time step is accepted once its Newton iteration has converged)",
                    "\"one\"",
                ));
            }
        } else {
            let end = t.end_time.ok_or_else(|| SceneError::invalid(path, "time.end_time", "an end time (s) > 0: required unless time.steady = true", "nothing"))?;
            positive("time.end_time", end)?;
            // Optional here: a coupled fluid is given each step's dt; `fluid run` requires it
            // (Scene::time_step).
            if let Some(dt) = t.dt {
                positive("time.dt", dt)?;
                let steps = (end / dt).ceil();
                check(path, "time.end_time", end, steps <= 1e7, &format!("at most 10⁷ time steps (end_time / dt = {steps:e})"))?;
            }
        }

        let n = &self.newton;
        check(path, "newton.tolerance", n.tolerance, n.tolerance > 0.0 && n.tolerance < 1.0, "a relative tolerance in (0, 1)")?;
        non_negative("newton.absolute_tolerance", n.absolute_tolerance)?;
        check(path, "newton.max_iterations", n.max_iterations, (1..=1000).contains(&n.max_iterations), "an integer in 1..=1000")?;
        check(path, "newton.jacobian_reuse", n.jacobian_reuse, (0.0..1.0).contains(&n.jacobian_reuse), "a contraction factor in [0, 1) (0: a fresh Jacobian every iteration)")?;
        non_negative("output.interval", self.output.interval)
    }
}

impl Boundary {
    fn validate(&self, path: &Path, i: usize) -> Result<(), SceneError> {
        let key = |k: &str| format!("boundary[{i}].{k}");
        let kind = self.kind.label();
        let needs = |k: &str, given: bool| -> Result<(), SceneError> {
            if given {
                Ok(())
            } else {
                Err(SceneError::invalid(path, &key(k), format!("`{k}` in a {kind} boundary"), "nothing"))
            }
        };
        let refuses = |k: &str, given: Option<String>| -> Result<(), SceneError> {
            match given {
                Some(v) => Err(SceneError::invalid(path, &key(k), format!("no `{k}` in a {kind} boundary"), v)),
                None => Ok(()),
            }
        };
        check(path, &key("name"), "\"\"", !self.name.is_empty(), "the name of a boundary of the mesh")?;
        let value = self.value.map(|v| format!("[{}, {}]", v[0], v[1]));
        let max_velocity = self.max_velocity.map(|v| v.to_string());
        let pressure = self.pressure.map(|v| v.to_string());
        let backflow = self.backflow.map(|v| v.to_string());
        match self.kind {
            BoundaryType::Velocity => {
                needs("value", self.value.is_some())?;
                refuses("max_velocity", max_velocity)?;
                refuses("pressure", pressure)?;
                refuses("backflow", backflow)?;
            }
            BoundaryType::Parabolic => {
                needs("max_velocity", self.max_velocity.is_some())?;
                refuses("value", value)?;
                refuses("pressure", pressure)?;
                refuses("backflow", backflow)?;
            }
            BoundaryType::Open => {
                refuses("value", value)?;
                refuses("max_velocity", max_velocity)?;
            }
            BoundaryType::NoSlip | BoundaryType::Slip => {
                refuses("value", value)?;
                refuses("max_velocity", max_velocity)?;
                refuses("pressure", pressure)?;
                refuses("backflow", backflow)?;
            }
        }
        if let Some(v) = self.value {
            for (c, x) in v.iter().enumerate() {
                check(path, &format!("{}[{c}]", key("value")), x, x.is_finite(), "a finite velocity (m/s)")?;
            }
        }
        if let Some(v) = self.max_velocity {
            check(path, &key("max_velocity"), v, v.is_finite(), "a finite velocity (m/s)")?;
        }
        if let Some(v) = self.pressure {
            check(path, &key("pressure"), v, v.is_finite(), "a finite pressure (Pa)")?;
        }
        if let Some(v) = self.backflow {
            check(path, &key("backflow"), v, v.is_finite() && v >= 0.0, "a finite backflow coefficient >= 0 (0: none; >= 0.5: energy-stable)")?;
        }
        Ok(())
    }
}

/// A run name usable as a folder name.
fn valid_name(name: &str) -> bool {
    !name.is_empty() && name != "." && name != ".." && !name.chars().any(|c| c == '/' || c == '\\' || c.is_control())
}

fn check<T: std::fmt::Display>(path: &Path, key: &str, value: T, ok: bool, expected: &str) -> Result<(), SceneError> {
    if ok {
        Ok(())
    } else {
        Err(SceneError::invalid(path, key, expected, value))
    }
}
