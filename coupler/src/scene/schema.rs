//! The coupled scene file's sections (SI units). Defaults live here and are documented, key by
//! key, in `examples/coupled_reference.toml`.

use fluid::coupling::CouplingSettings;
use fluid::scene::{Boundary, DefaultBoundary, FluidSection, MeshSection, NewtonSection};
use serde::{Deserialize, Serialize};

/// `[coupling]`: the coupling of a run — its step, the coupling scheme, what the fluid sees of the
/// grains, the output pace and how the solvers are launched. One struct from the scene file down:
/// the keys of the fluid's [`CouplingSettings`] are written flat in the section and land in
/// `settings`, which the fluid is given as it is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CouplingSection {
    /// Coupled step (s): the `dt` of every STEP command, the one step both solvers advance by.
    pub dt: f64,
    /// Predictor–corrector (Constant et al. 2021): the grains advance with α f₀ + (1 − α) f₁.
    pub predictor_corrector: bool,
    /// Weight α of the prediction's force f₀, in [0, 1].
    pub alpha: f64,
    /// The fluid sees a disk of radius r as the volume π r² × volume_scale, in (0, 1].
    pub volume_scale: f64,
    /// Porosity method, its clamp and the drag exponent (keys `porosity`, `min_porosity`,
    /// `drag_exponent`), with the fluid's defaults.
    #[serde(flatten)]
    pub settings: CouplingSettings,
    /// Simulated time between the VTK frames of both solvers (s); 0: first and last only.
    pub output_interval: f64,
    /// Longest a solver may take from launch to ready (s), column preparation included.
    pub startup_timeout: f64,
    /// Command line of an external fluid process instead of the built-in `fluid couple`; a
    /// relative program path (one with a `/`) is resolved against the scene file's folder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fluid_command: Option<Vec<String>>,
}

impl Default for CouplingSection {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            predictor_corrector: true,
            alpha: 0.5,
            volume_scale: 1.0,
            settings: CouplingSettings::default(),
            output_interval: 0.02,
            startup_timeout: 60.0,
            fluid_command: None,
        }
    }
}

/// The keys of `[coupling]`, in file order. serde's `flatten` cannot be combined with
/// `deny_unknown_fields`, so the section is read key by key: an unknown key is refused by name
/// (with the list of these), and every value is read in place, so that an error names its key
/// path and line as for the derived sections.
#[derive(Deserialize)]
#[serde(field_identifier, rename_all = "snake_case")]
enum CouplingKey {
    Dt,
    PredictorCorrector,
    Alpha,
    VolumeScale,
    Porosity,
    MinPorosity,
    DragExponent,
    OutputInterval,
    StartupTimeout,
    FluidCommand,
}

impl<'de> Deserialize<'de> for CouplingSection {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Section;
        impl<'de> serde::de::Visitor<'de> for Section {
            type Value = CouplingSection;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a [coupling] table")
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<CouplingSection, A::Error> {
                let mut c = CouplingSection::default();
                while let Some(key) = map.next_key()? {
                    match key {
                        CouplingKey::Dt => c.dt = map.next_value()?,
                        CouplingKey::PredictorCorrector => c.predictor_corrector = map.next_value()?,
                        CouplingKey::Alpha => c.alpha = map.next_value()?,
                        CouplingKey::VolumeScale => c.volume_scale = map.next_value()?,
                        CouplingKey::Porosity => c.settings.porosity = map.next_value()?,
                        CouplingKey::MinPorosity => c.settings.min_porosity = map.next_value()?,
                        CouplingKey::DragExponent => c.settings.drag_exponent = map.next_value()?,
                        CouplingKey::OutputInterval => c.output_interval = map.next_value()?,
                        CouplingKey::StartupTimeout => c.startup_timeout = map.next_value()?,
                        CouplingKey::FluidCommand => c.fluid_command = Some(map.next_value()?),
                    }
                }
                Ok(c)
            }
        }
        deserializer.deserialize_map(Section)
    }
}

/// A coupled scene file (an *envelope* around a granular and a fluid scene).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Envelope {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub coupling: CouplingSection,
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
    ("grains.time.dt", "the coupled step is coupling.dt, the one step both solvers take (time.dt is the control step of a dry `granular run` only; the column preparation's is column.preparation.dt); remove grains.time.dt"),
    ("grains.output.interval", "both solvers write frames every coupling.output_interval; remove grains.output.interval"),
    ("flow.name", "the run's name is the top-level `name`; move it there"),
    ("flow.time", "the coupled step is coupling.dt and the run ends with the grains (grains.time.max_time); remove [flow.time]"),
    ("flow.output", "both solvers write frames every coupling.output_interval; remove [flow.output]"),
    ("flow.porosity", "the porosity comes from the grains; remove [flow.porosity]"),
];
