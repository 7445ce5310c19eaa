//! The coupled scene file's sections (SI units). Defaults live here and are documented, key by
//! key, in `examples/coupled_reference.toml`.

use fluid::coupling::drag::DragExponent;
use fluid::coupling::porosity::PorosityMethod;
use fluid::coupling::CouplingSettings;
use fluid::scene::{Boundary, DefaultBoundary, FluidSection, MeshSection, NewtonSection};
use serde::{Deserialize, Serialize};

/// The coupling of a run: its step, the coupling scheme, what the fluid sees of the grains, the
/// output pace and how the solvers are launched.
#[derive(Clone, Debug, PartialEq)]
pub struct CouplingSection {
    /// Coupled step (s): the fluid step and the granular control step.
    pub dt: f64,
    /// Predictor–corrector (Constant et al. 2021): the grains advance with α f₀ + (1 − α) f₁.
    pub predictor_corrector: bool,
    /// Weight α of the prediction's force f₀, in [0, 1].
    pub alpha: f64,
    /// The fluid sees a disk of radius r as the volume π r² × volume_scale, in (0, 1].
    pub volume_scale: f64,
    /// Porosity method, its clamp and the drag exponent.
    pub settings: CouplingSettings,
    /// Simulated time between the VTK frames of both solvers (s); 0: first and last only.
    pub output_interval: f64,
    /// Longest a solver may take from launch to ready (s), column preparation included.
    pub startup_timeout: f64,
    /// Command line of an external fluid process instead of the built-in `fluid couple`; a
    /// relative program path (one with a `/`) is resolved against the scene file's folder.
    pub fluid_command: Option<Vec<String>>,
}

impl Default for CouplingSection {
    fn default() -> Self {
        CouplingFile::default().into()
    }
}

/// `[coupling]` as written in the file: the keys of [`CouplingSettings`] flattened into it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct CouplingFile {
    pub dt: f64,
    pub predictor_corrector: bool,
    pub alpha: f64,
    pub volume_scale: f64,
    pub porosity: PorosityMethod,
    pub min_porosity: f64,
    pub drag_exponent: DragExponent,
    pub output_interval: f64,
    pub startup_timeout: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fluid_command: Option<Vec<String>>,
}

impl Default for CouplingFile {
    fn default() -> Self {
        let settings = CouplingSettings::default();
        Self {
            dt: 1e-3,
            predictor_corrector: true,
            alpha: 0.5,
            volume_scale: 1.0,
            porosity: settings.porosity,
            min_porosity: settings.min_porosity,
            drag_exponent: settings.drag_exponent,
            output_interval: 0.02,
            startup_timeout: 60.0,
            fluid_command: None,
        }
    }
}

impl From<CouplingFile> for CouplingSection {
    fn from(c: CouplingFile) -> Self {
        Self {
            dt: c.dt,
            predictor_corrector: c.predictor_corrector,
            alpha: c.alpha,
            volume_scale: c.volume_scale,
            settings: CouplingSettings { porosity: c.porosity, min_porosity: c.min_porosity, drag_exponent: c.drag_exponent },
            output_interval: c.output_interval,
            startup_timeout: c.startup_timeout,
            fluid_command: c.fluid_command,
        }
    }
}

impl From<&CouplingSection> for CouplingFile {
    fn from(c: &CouplingSection) -> Self {
        Self {
            dt: c.dt,
            predictor_corrector: c.predictor_corrector,
            alpha: c.alpha,
            volume_scale: c.volume_scale,
            porosity: c.settings.porosity,
            min_porosity: c.settings.min_porosity,
            drag_exponent: c.settings.drag_exponent,
            output_interval: c.output_interval,
            startup_timeout: c.startup_timeout,
            fluid_command: c.fluid_command.clone(),
        }
    }
}

/// A coupled scene file (an *envelope* around a granular and a fluid scene).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Envelope {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub coupling: CouplingFile,
    pub grains: granular::scene::Scene,
    #[serde(default)]
    pub flow: Option<FlowFile>,
}

/// `[flow]`: a fluid scene without the sections the coupling owns (name, time, output,
/// porosity; see [`OWNED`]).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct FlowFile {
    /// Default: the grains' gravity, which it must equal.
    #[serde(default)]
    pub gravity: Option<[f64; 2]>,
    #[serde(default)]
    pub default_boundary: Option<DefaultBoundary>,
    pub fluid: FluidSection,
    pub mesh: MeshSection,
    #[serde(default, rename = "boundary")]
    pub boundaries: Vec<Boundary>,
    #[serde(default)]
    pub newton: NewtonSection,
}

/// Top-level keys that make a file a coupled scene; a file with none of them is a plain
/// granular scene.
pub(crate) const ENVELOPE_SECTIONS: [&str; 3] = ["coupling", "grains", "flow"];

/// Keys of the sub-scenes that the coupling sets, and what to do instead.
pub(crate) const OWNED: [(&str, &str); 7] = [
    ("grains.name", "the run's name is the top-level `name`; move it there"),
    ("grains.time.dt", "the coupled step is coupling.dt; remove grains.time.dt"),
    ("grains.output.interval", "both solvers write frames every coupling.output_interval; remove grains.output.interval"),
    ("flow.name", "the run's name is the top-level `name`; move it there"),
    ("flow.time", "the coupled step is coupling.dt and the run ends with the grains (grains.time.max_time); remove [flow.time]"),
    ("flow.output", "both solvers write frames every coupling.output_interval; remove [flow.output]"),
    ("flow.porosity", "the porosity comes from the grains; remove [flow.porosity]"),
];
