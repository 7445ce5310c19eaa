//! Coupled scene files (TOML): a `[coupling]` section, a granular scene in `[grains]` and, for an
//! immersed run, a fluid scene in `[flow]`. Every key is documented in
//! `examples/coupled_reference.toml`. A file without `[flow]` is a dry coupled scene; a plain
//! granular scene file (none of the three sections) loads as a dry scene with the default
//! coupling and `coupling.dt` = its `time.dt`.
//!
//! The coupled step has one source, `coupling.dt`, which reaches the solvers only as the `dt` of
//! each STEP command: `[grains.time] dt` and `[flow.time]` are refused, and neither child scene
//! carries it (the column preparation has its own step, `column.preparation.dt`).
//!
//! The sub-scenes are checked by the solvers' own validation (errors get the section prefix:
//! `grains.materials.grain_density`); the coupler then writes each child process a standalone
//! scene ([`CoupledScene::granular_scene_toml`], [`CoupledScene::fluid_scene_toml`]) in which the
//! keys the coupling owns (end time, output interval, gravity) are set.

mod checks;
mod error;
mod schema;
#[cfg(test)]
mod tests;

pub use error::CoupledSceneError;
pub use schema::CouplingSection;

use schema::{Envelope, FlowFile, ENVELOPE_SECTIONS, OWNED};
use schemas::files::parse_toml;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A coupled scene, validated, with every default filled in.
#[derive(Clone, Debug)]
pub struct CoupledScene {
    /// Name of the run (default: the file stem); outputs go to `out/<name>`.
    pub name: String,
    pub coupling: CouplingSection,
    /// The granular scene, with `name` and `output.interval` (= coupling.output_interval) set; its
    /// `time.dt`, the control step of a dry `granular run`, plays no part in a coupled run. Its
    /// `source` is the envelope's file, so relative packing files resolve against the envelope's
    /// folder.
    pub grains: granular::scene::LoadedScene,
    /// The fluid scene of an immersed run, with `name`, gravity, `time.end_time`
    /// (= grains.time.max_time, no `time.dt`) and `output.interval` set; `source` as for `grains`.
    pub flow: Option<fluid::scene::LoadedScene>,
}

impl CoupledScene {
    /// Reads, parses and validates a coupled (or plain granular) scene file.
    pub fn load(path: &Path) -> Result<Self, CoupledSceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| CoupledSceneError::from(schemas::files::SceneFileError::Read { path: path.to_path_buf(), source }))?;
        Self::parse(&text, path, Some(path))
    }

    /// A scene given as text (a built-in scene), labelled `label` in error messages and named
    /// after it by default; relative file names in it are taken relative to the working directory.
    pub fn from_text(text: &str, label: &str) -> Result<Self, CoupledSceneError> {
        Self::parse(text, Path::new(label), None)
    }

    /// Whether the run has a fluid (a `[flow]` section).
    pub fn is_immersed(&self) -> bool {
        self.flow.is_some()
    }

    /// The `FLAG_*` bits of this scene's commands (without `FLAG_OUTPUT`): a fluid, and the
    /// predictor–corrector when it has one. They decide the phases of every step.
    pub fn step_flags(&self) -> u32 {
        use schemas::protocol::{FLAG_FLUID, FLAG_PREDICTOR_CORRECTOR};
        match (self.is_immersed(), self.coupling.predictor_corrector) {
            (false, _) => 0,
            (true, false) => FLAG_FLUID,
            (true, true) => FLAG_FLUID | FLAG_PREDICTOR_CORRECTOR,
        }
    }

    /// The whole coupled scene with defaults filled and file paths absolute, as TOML (written to
    /// `DIR/scene.toml` and into the MCAP metadata); it loads back to the same scene.
    pub fn resolved_toml(&self) -> String {
        #[derive(Serialize)]
        struct Resolved<'a> {
            name: &'a str,
            coupling: &'a CouplingSection,
            grains: toml::Table,
            #[serde(skip_serializing_if = "Option::is_none")]
            flow: Option<toml::Table>,
        }
        let resolved = Resolved {
            name: &self.name,
            coupling: &self.coupling,
            grains: without_owned(&self.granular_scene_toml(), "grains"),
            flow: self.fluid_scene_toml().map(|text| without_owned(&text, "flow")),
        };
        toml::to_string(&resolved).expect("a coupled scene always serialises to TOML")
    }

    /// A standalone granular scene for the granular process (`granular::scene::LoadedScene::load`
    /// accepts it): output.interval = coupling.output_interval, the packing file's path absolute.
    /// The process steps by the STEP commands' dt; the scene's `time.dt` is the dry run's.
    pub fn granular_scene_toml(&self) -> String {
        let mut grains = self.grains.clone();
        if let Some(packing) = &mut grains.scene.packing {
            packing.file = absolute(self.grains.resolve(&packing.file));
        }
        grains.resolved_toml()
    }

    /// A standalone fluid scene for the fluid process (`fluid::scene::LoadedScene::load` accepts
    /// it), with the coupling's end time, output interval and gravity and no `time.dt` (the
    /// process steps by the STEP commands' dt), the mesh file's path absolute; `None` for a dry
    /// scene.
    pub fn fluid_scene_toml(&self) -> Option<String> {
        self.flow.as_ref().map(fluid::scene::LoadedScene::resolved_toml)
    }

    /// When the coupled run stops: the grains' rest criterion (`[grains.time]`) checked every
    /// coupled step.
    pub fn rest_criterion(&self) -> granular::pipeline::RestCriterion {
        granular::pipeline::RestCriterion { dt: self.coupling.dt, ..self.grains.scene.time.rest_criterion() }
    }

    /// The input files the scene names (scene key, absolute path): the grains' packing and the
    /// fluid's gmsh mesh, when it has them. A run stores them in its log.
    pub fn input_files(&self) -> Vec<(&'static str, PathBuf)> {
        let mut files = Vec::new();
        if let Some(packing) = &self.grains.scene.packing {
            files.push(("grains.packing.file", absolute(self.grains.resolve(&packing.file))));
        }
        if let Some(mesh) = self.flow.as_ref().and_then(|f| f.scene.mesh.file.as_ref().map(|m| f.resolve(m))) {
            files.push(("flow.mesh.file", absolute(mesh)));
        }
        files
    }

    /// The scene text `text` with the input files of `files` (scene key as in
    /// [`CoupledScene::input_files`], new path) in place of the recorded ones; `None` if `text` is
    /// not TOML or names no such key.
    pub fn with_input_files(text: &str, files: &[(String, PathBuf)]) -> Option<String> {
        let mut table: toml::Table = text.parse().ok()?;
        for (key, path) in files {
            let mut keys: Vec<&str> = key.split('.').collect();
            let last = keys.pop()?;
            let mut node = &mut table;
            for k in keys {
                node = node.get_mut(k)?.as_table_mut()?;
            }
            *node.get_mut(last)? = toml::Value::String(path.display().to_string());
        }
        Some(toml::to_string(&table).expect("a TOML table serialises"))
    }

    /// A plain granular scene, or a coupled one.
    fn parse(text: &str, label: &Path, source: Option<&Path>) -> Result<Self, CoupledSceneError> {
        let raw: toml::Table = parse_toml(text).map_err(|e| CoupledSceneError::parse(label, e))?;
        if !ENVELOPE_SECTIONS.iter().any(|k| raw.contains_key(*k)) {
            return Self::plain(text, label, source);
        }
        check_owned(&raw, label)?;
        if !raw.contains_key("grains") {
            return Err(schemas::files::SceneFileError::Parse { path: label.into(), key: "grains".into(), message: "missing: a coupled scene needs a [grains] section (a granular scene, keys of examples/reference.toml)".into() }.into());
        }
        let envelope: Envelope = parse_toml(text).map_err(|e| CoupledSceneError::parse(label, e))?;
        Self::assemble(envelope, label, source)
    }

    /// A plain granular scene as a dry coupled scene: coupling.dt = time.dt, output interval =
    /// output.interval, the other coupling keys at their defaults.
    fn plain(text: &str, label: &Path, source: Option<&Path>) -> Result<Self, CoupledSceneError> {
        let mut grains = match source {
            Some(path) => granular::scene::LoadedScene::load(path)?,
            None => granular::scene::LoadedScene::from_text(text, &label.to_string_lossy())?,
        };
        let name = grains.scene.name.clone().unwrap_or_else(|| stem(label));
        check_name(label, &name)?;
        grains.scene.name = Some(name.clone());
        let coupling = CouplingSection { dt: grains.scene.time.dt, output_interval: grains.scene.output.interval, ..CouplingSection::default() };
        Ok(Self { name, coupling, grains, flow: None })
    }

    /// Validates the envelope's sections and their agreement, and sets the keys the coupling owns.
    fn assemble(envelope: Envelope, label: &Path, source: Option<&Path>) -> Result<Self, CoupledSceneError> {
        let name = envelope.name.unwrap_or_else(|| stem(label));
        check_name(label, &name)?;
        let mut c = envelope.coupling;
        checks::coupling(label, &c)?;
        let mut scene = envelope.grains;
        scene.name = Some(name.clone());
        scene.output.interval = c.output_interval;
        scene.validate(label).map_err(|e| CoupledSceneError::in_grains(label, e))?;
        checks::steps(label, c.dt, scene.time.max_time)?;
        let grains = granular::scene::LoadedScene { scene, source: source.map(Path::to_path_buf) };
        let flow = envelope.flow.map(|flow| flow_scene(flow, &c, &grains, label, source)).transpose()?;
        if let Some(command) = &mut c.fluid_command {
            if flow.is_none() {
                return Err(CoupledSceneError::invalid(label, "coupling.fluid_command", "no fluid command in a dry scene (it has no [flow] section)", format!("{command:?}")));
            }
            command[0] = resolve_program(&command[0], source);
        }
        Ok(Self { name, coupling: c, grains, flow })
    }
}

/// The fluid scene of `[flow]`: the coupling's end time, output interval and gravity set (no
/// step: the fluid steps by the STEP commands' dt), validated by the fluid loader and checked
/// against the grains' box and disks.
fn flow_scene(flow: FlowFile, c: &CouplingSection, grains: &granular::scene::LoadedScene, label: &Path, source: Option<&Path>) -> Result<fluid::scene::LoadedScene, CoupledSceneError> {
    let g = &grains.scene;
    checks::gravity(label, g.gravity, flow.gravity)?;
    let mut time: fluid::scene::TimeSection = toml::from_str("").expect("every key of a fluid [time] section is optional");
    time.end_time = Some(g.time.max_time);
    let mut scene = fluid::scene::Scene {
        name: g.name.clone(),
        gravity: g.gravity,
        default_boundary: flow.default_boundary,
        fluid: flow.fluid,
        mesh: flow.mesh,
        boundaries: flow.boundaries,
        porosity: fluid::scene::PorositySection::default(),
        time,
        newton: flow.newton,
        output: fluid::scene::OutputSection { interval: c.output_interval },
    };
    scene.fill_defaults();
    scene.validate(label).map_err(|e| CoupledSceneError::in_flow(label, e))?;
    if let Some(rectangle) = &scene.mesh.rectangle {
        checks::rectangle(label, rectangle, &g.domain, checks::largest_disk_diameter(label, grains)?)?;
    }
    Ok(fluid::scene::LoadedScene { scene, source: source.map(Path::to_path_buf), label: label.to_path_buf() })
}

/// Refuses the keys of [`OWNED`] (`flow.time`, `grains.time.dt`, …), naming what to do instead.
fn check_owned(raw: &toml::Table, label: &Path) -> Result<(), CoupledSceneError> {
    match OWNED.iter().find(|(key, _)| lookup(raw, key).is_some()) {
        Some((key, message)) => Err(CoupledSceneError::Owned { path: label.into(), key: key.to_string(), message: message.to_string() }),
        None => Ok(()),
    }
}

/// The value at a dotted key path of a TOML table.
fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let (first, rest) = key.split_once('.').map_or((key, None), |(a, b)| (a, Some(b)));
    let value = table.get(first)?;
    match rest {
        None => Some(value),
        Some(rest) => lookup(value.as_table()?, rest),
    }
}

/// A child scene's TOML as the envelope's `section` table: the keys the coupling owns removed.
fn without_owned(child: &str, section: &str) -> toml::Table {
    let mut table: toml::Table = toml::from_str(child).expect("a resolved scene is valid TOML");
    for (key, _) in OWNED {
        if let Some(path) = key.strip_prefix(section).and_then(|k| k.strip_prefix('.')) {
            remove(&mut table, path);
        }
    }
    table
}

/// Removes the value at a dotted key path, if present.
fn remove(table: &mut toml::Table, key: &str) {
    match key.split_once('.') {
        None => {
            table.remove(key);
        }
        Some((first, rest)) => {
            if let Some(inner) = table.get_mut(first).and_then(toml::Value::as_table_mut) {
                remove(inner, rest);
            }
        }
    }
}

/// A run name usable as a folder name.
fn check_name(label: &Path, name: &str) -> Result<(), CoupledSceneError> {
    let ok = !name.is_empty() && name != "." && name != ".." && !name.chars().any(|c| c == '/' || c == '\\' || c.is_control());
    if ok {
        Ok(())
    } else {
        Err(CoupledSceneError::invalid(label, "name", "a non-empty name without '/', '\\' or control characters, other than \".\" and \"..\"", format!("{name:?}")))
    }
}

/// The file stem of a scene's path or label.
fn stem(label: &Path) -> String {
    label.file_stem().map_or_else(|| "scene".to_string(), |s| s.to_string_lossy().into_owned())
}

/// A program path with a `/` (not a bare name looked up in PATH), relative to the scene file's
/// folder, made absolute.
fn resolve_program(program: &str, source: Option<&Path>) -> String {
    let path = Path::new(program);
    match source.and_then(Path::parent) {
        Some(dir) if path.is_relative() && path.components().count() > 1 => absolute(dir.join(path)).to_string_lossy().into_owned(),
        _ => program.to_string(),
    }
}

/// `file` as an absolute path (unchanged if the working directory is unknown).
fn absolute(file: PathBuf) -> PathBuf {
    std::path::absolute(&file).unwrap_or(file)
}
