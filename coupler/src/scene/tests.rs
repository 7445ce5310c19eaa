//! Coupled scene files: the examples load, every error class names the file and the key path,
//! and the child scenes round-trip through the solvers' own loaders.

use super::*;
use fluid::coupling::drag::{DragExponent, DragLaw};
use granular::output::packing::Packing;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grainflow-coupled-scene-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The example files that are coupled scenes (they have a [coupling], [grains] or [flow] section).
fn coupled_examples() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(examples()).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "toml")).collect();
    files.sort();
    files.retain(|p| {
        let raw: toml::Table = toml::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        ENVELOPE_SECTIONS.iter().any(|k| raw.contains_key(*k))
    });
    files
}

/// A small immersed scene; the error tests break one thing in it.
const BASE: &str = r#"
[coupling]
dt = 1e-3
[grains.materials]
grain_density = 1840.0
grain_grain_friction = 0.9
grain_wall_friction = 0.3
[grains.box]
width = 0.2
height = 0.1
[grains.column]
width = 0.05
aspect_ratio = 1.0
disk_diameter = 2.15e-3
grains = [{ disks = 3, fraction = 1.0 }]
[flow]
default_boundary = "no_slip"
[flow.fluid]
density = 1000.0
viscosity = 1e-3
[flow.mesh]
rectangle = { width = 0.2, height = 0.1, nx = 20, ny = 10 }
"#;

/// BASE with `line` inserted after the line `after`.
fn with(after: &str, line: &str) -> String {
    assert!(BASE.contains(after), "{after:?} is not a line of BASE");
    BASE.replacen(&format!("{after}\n"), &format!("{after}\n{line}\n"), 1)
}

/// The message of the error `text` gives, labelled `case.toml`; it must name the file and the key
/// path (``case.toml: key `<key>`:``) and contain every one of `parts`.
fn assert_error(text: &str, key: &str, parts: &[&str]) {
    let message = CoupledScene::from_text(text, "case.toml").expect_err("the scene must be refused").to_string();
    for part in [format!("case.toml: key `{key}`")].iter().map(String::as_str).chain(parts.iter().copied()) {
        assert!(message.contains(part), "{message:?} should contain {part:?}");
    }
}

/// The grains' scene with its packing path absolute, as the child scene and the resolved envelope
/// state it.
fn with_absolute_packing(scene: &CoupledScene) -> granular::scene::Scene {
    let mut grains = scene.grains.scene.clone();
    if let Some(p) = &mut grains.packing {
        p.file = absolute(scene.grains.resolve(&p.file));
    }
    grains
}

#[test]
fn every_coupled_example_loads() {
    let files = coupled_examples();
    let names: Vec<String> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    for expected in ["coupled_reference.toml", "default.toml", "immersed_column.toml", "settling_disk.toml"] {
        assert!(names.iter().any(|n| n == expected), "{expected} is not a coupled example: {names:?}");
    }
    for file in files {
        let scene = CoupledScene::load(&file).unwrap_or_else(|e| panic!("{e}"));
        assert!(scene.is_immersed(), "{}", file.display());
        assert_eq!(scene.flow.as_ref().unwrap().scene.time.dt, None, "the fluid scene carries no step");
        assert_eq!(scene.rest_criterion().dt, scene.coupling.dt);
    }
}

#[test]
fn plain_granular_scenes_load_as_dry_scenes() {
    for name in ["dry_column.toml", "dry_default.toml", "reference.toml"] {
        let path = examples().join(name);
        let scene = CoupledScene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let direct = granular::scene::LoadedScene::load(&path).unwrap();
        assert!(!scene.is_immersed() && scene.fluid_scene_toml().is_none());
        assert_eq!(scene.grains.scene, direct.scene, "{name}: a plain scene is the granular loader's");
        assert_eq!(scene.name, direct.name());
        let expected = CouplingSection { dt: direct.scene.time.dt, output_interval: direct.scene.output.interval, ..CouplingSection::default() };
        assert_eq!(scene.coupling, expected);
    }
}

#[test]
fn the_built_in_default_is_an_immersed_collapse_at_a_1() {
    let scene = CoupledScene::from_text(include_str!("../../../examples/default.toml"), "default").unwrap();
    assert_eq!(scene.name, "default");
    assert!(scene.is_immersed());
    assert_eq!(scene.grains.scene.column.as_ref().unwrap().aspect_ratio, 1.0);
}

#[test]
fn the_reference_states_every_coupling_key_at_its_default() {
    let path = examples().join("coupled_reference.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(CoupledScene::load(&path).unwrap().coupling, CouplingSection::default());
    let raw: toml::Table = toml::from_str(&text).unwrap();
    let documented = raw["coupling"].as_table().unwrap();
    let every = toml::Table::try_from(CouplingSection { fluid_command: Some(vec!["x".into()]), ..CouplingSection::default() }).unwrap();
    for key in every.keys() {
        assert!(documented.contains_key(key) || text.contains(&format!("# {key} = ")), "coupling.{key} is not documented");
    }
}

#[test]
fn unknown_keys_are_refused_in_every_section() {
    assert_error(&format!("colour = 1\n{BASE}"), "colour", &["unknown field"]);
    assert_error(&with("dt = 1e-3", "colour = 1"), "coupling.colour", &["unknown field"]);
    assert_error(&with("grain_density = 1840.0", "colour = 1"), "grains.materials.colour", &["unknown field"]);
    assert_error(&with("default_boundary = \"no_slip\"", "colour = 1"), "flow.colour", &["unknown field"]);
    assert_error(&with("viscosity = 1e-3", "colour = 1"), "flow.fluid.colour", &["unknown field"]);
}

#[test]
fn the_fluid_coupling_keys_are_read_in_place() {
    // porosity, min_porosity and drag_exponent land in the fluid's CouplingSettings; their errors
    // name the key and the line as those of the other keys do.
    assert_error(&with("dt = 1e-3", "min_porosity = \"x\""), "coupling.min_porosity", &["expected f64", "line 4"]);
    assert_error(&with("dt = 1e-3", "porosity = \"lumpy\""), "coupling.porosity", &["unknown variant `lumpy`", "line 4"]);
    assert_error(&with("dt = 1e-3", "drag_exponent = { fixd = 1.8 }"), "coupling.drag_exponent", &["unknown variant `fixd`", "line 4"]);
    assert_error(&with("dt = 1e-3", "colour = 1"), "coupling.colour", &["expected one of `dt`", "`min_porosity`", "`fluid_command`", "line 4"]);
    let scene = CoupledScene::from_text(&with("dt = 1e-3", "porosity = \"exact\"\nmin_porosity = 0.3\ndrag_exponent = { fixed = 1.8 }"), "case.toml").unwrap();
    let expected = fluid::coupling::CouplingSettings { porosity: fluid::coupling::porosity::PorosityMethod::Exact, min_porosity: 0.3, drag_exponent: DragExponent::Fixed(1.8) };
    assert_eq!(scene.coupling.settings, expected);
}

#[test]
fn flow_time_is_refused() {
    assert_error(&format!("{BASE}[flow.time]\ndt = 1e-3\nend_time = 1.0\n"), "flow.time", &["coupling.dt", "remove [flow.time]"]);
}

#[test]
fn grains_time_dt_is_refused() {
    assert_error(&format!("{BASE}[grains.time]\ndt = 1e-3\n"), "grains.time.dt", &["coupling.dt"]);
}

#[test]
fn the_coupled_step_reaches_neither_child_scene() {
    let scene = CoupledScene::from_text(&BASE.replace("dt = 1e-3", "dt = 2e-3"), "case.toml").unwrap();
    assert_eq!((scene.coupling.dt, scene.rest_criterion().dt), (2e-3, 2e-3));
    // The grains keep the dry run's default control step, which a coupled run never reads, and
    // prepare their column with its own step.
    let grains = granular::scene::LoadedScene::from_text(&scene.granular_scene_toml(), "grains.toml").unwrap();
    let defaults = granular::scene::TimeSection::default();
    assert_eq!(grains.scene.time.dt, defaults.dt);
    assert_eq!(grains.scene.column.unwrap().preparation.dt, granular::scene::Preparation::default().dt);
    let flow = fluid::scene::LoadedScene::from_text(&scene.fluid_scene_toml().unwrap(), "flow.toml").unwrap();
    assert_eq!(flow.scene.time.dt, None);
    let resolved: toml::Table = scene.resolved_toml().parse().unwrap();
    assert!(resolved["grains"].get("time").and_then(|t| t.get("dt")).is_none(), "{resolved}");
    assert!(resolved["flow"].get("time").is_none(), "{resolved}");
}

#[test]
fn the_other_owned_keys_are_refused() {
    assert_error(&BASE.replace("[grains.materials]", "[grains]\nname = \"x\"\n[grains.materials]"), "grains.name", &["top-level `name`"]);
    assert_error(&format!("{BASE}[grains.output]\ninterval = 0.1\n"), "grains.output.interval", &["coupling.output_interval"]);
    assert_error(&with("[flow]", "name = \"x\""), "flow.name", &["top-level `name`"]);
    assert_error(&format!("{BASE}[flow.output]\ninterval = 0.1\n"), "flow.output", &["coupling.output_interval"]);
    assert_error(&format!("{BASE}[flow.porosity]\nvalue = 0.5\n"), "flow.porosity", &["comes from the grains"]);
}

#[test]
fn flow_gravity_must_equal_the_grains_gravity() {
    assert_error(&with("[flow]", "gravity = [0.0, -10.0]"), "flow.gravity", &["grains.gravity = [0, -9.81]", "[0, -10]"]);
    let same = CoupledScene::from_text(&with("[flow]", "gravity = [0.0, -9.81]"), "case.toml").unwrap();
    assert_eq!(same.flow.unwrap().scene.gravity, [0.0, -9.81]);
}

#[test]
fn the_mesh_must_contain_the_box() {
    let text = BASE.replace("width = 0.2, height = 0.1, nx = 20", "width = 0.15, height = 0.1, nx = 15");
    assert_error(&text, "flow.mesh.rectangle", &["containing the grains' box [0, 0.2] × [0, 0.1]", "[0, 0.15] × [0, 0.1]"]);
}

#[test]
fn the_mesh_must_not_be_finer_than_the_disks() {
    let text = BASE.replace("nx = 20, ny = 10", "nx = 200, ny = 100");
    assert_error(&text, "flow.mesh.rectangle", &["largest disk diameter 0.00215 m", "= 0.001 m"]);
    // A packing's disks are read from its file.
    let packing = examples().join("settling_disk_packing.json");
    let disk = std::fs::read_to_string(examples().join("settling_disk.toml")).unwrap().replace("settling_disk_packing.json", &packing.to_string_lossy()).replace("nx = 4, ny = 20", "nx = 40, ny = 200");
    let message = CoupledScene::from_text(&disk, "case.toml").unwrap_err().to_string();
    assert!(message.contains("case.toml: key `flow.mesh.rectangle`") && message.contains("largest disk diameter 0.00215 m"), "{message}");
}

#[test]
fn alpha_must_be_in_0_1() {
    assert_error(&with("dt = 1e-3", "alpha = 1.5"), "coupling.alpha", &["[0, 1]", "1.5"]);
}

#[test]
fn volume_scale_must_be_in_0_1() {
    assert_error(&with("dt = 1e-3", "volume_scale = 0.0"), "coupling.volume_scale", &["(0, 1]"]);
    assert_error(&with("dt = 1e-3", "volume_scale = 1.2"), "coupling.volume_scale", &["(0, 1]"]);
}

#[test]
fn the_other_coupling_keys_are_range_checked() {
    let cases = [
        ("dt = 0.0", "coupling.dt"),
        ("min_porosity = 1.0", "coupling.min_porosity"),
        ("drag_exponent = { fixed = -1.0 }", "coupling.drag_exponent.fixed"),
        ("output_interval = -0.1", "coupling.output_interval"),
        ("startup_timeout = 0.0", "coupling.startup_timeout"),
        ("fluid_command = []", "coupling.fluid_command"),
    ];
    for (line, key) in cases {
        assert_error(&BASE.replace("dt = 1e-3", line), key, &["expected"]);
    }
    assert_error(&BASE.replace("dt = 1e-3", "dt = 1e-9"), "coupling.dt", &["10⁷ coupled steps"]);
}

#[test]
fn a_coupled_scene_needs_grains() {
    assert_error("[coupling]\ndt = 1e-3\n", "grains", &["[grains] section"]);
}

#[test]
fn sub_scene_errors_name_the_file_and_the_section() {
    assert_error(&BASE.replace("grain_density = 1840.0", "grain_density = -1.0"), "grains.materials.grain_density", &["> 0", "-1"]);
    assert_error(&BASE.replace("viscosity = 1e-3", "viscosity = 0.0"), "flow.fluid.viscosity", &["> 0"]);
    assert_error(&BASE.replace("nx = 20, ny = 10", "nx = \"many\", ny = 10"), "flow.mesh.rectangle.nx", &["line 22"]);
}

#[test]
fn a_dry_coupled_scene_has_no_fluid() {
    let dry = BASE.split("[flow]").next().unwrap();
    let scene = CoupledScene::from_text(dry, "dry.toml").unwrap();
    assert!(!scene.is_immersed() && scene.fluid_scene_toml().is_none());
    assert_eq!(scene.name, "dry");
    assert_error(&dry.replace("dt = 1e-3", "fluid_command = [\"./fluid.py\"]"), "coupling.fluid_command", &["dry scene"]);
}

#[test]
fn relative_fluid_programs_resolve_against_the_scene_folder() {
    let scene = Some(Path::new("/data/runs/scene.toml"));
    assert_eq!(resolve_program("bin/fluid", scene), "/data/runs/bin/fluid");
    assert_eq!(resolve_program("python3", scene), "python3");
    assert_eq!(resolve_program("/usr/bin/fluid", scene), "/usr/bin/fluid");
    assert_eq!(resolve_program("bin/fluid", None), "bin/fluid");
}

#[test]
fn child_scenes_round_trip_through_the_solvers_loaders() {
    let dir = scratch("children");
    for file in coupled_examples() {
        let scene = CoupledScene::load(&file).unwrap();
        let granular_file = dir.join(format!("{}_granular.toml", scene.name));
        std::fs::write(&granular_file, scene.granular_scene_toml()).unwrap();
        let grains = granular::scene::LoadedScene::load(&granular_file).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(grains.scene, with_absolute_packing(&scene));
        let fluid_file = dir.join(format!("{}_fluid.toml", scene.name));
        std::fs::write(&fluid_file, scene.fluid_scene_toml().unwrap()).unwrap();
        let flow = fluid::scene::LoadedScene::load(&fluid_file).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(flow.scene, scene.flow.as_ref().unwrap().scene);
        let t = &flow.scene.time;
        assert_eq!((t.dt, t.end_time, flow.scene.gravity), (None, Some(scene.grains.scene.time.max_time), scene.grains.scene.gravity));
        if scene.name == "settling_disk" {
            // The packing (absolute path) and the mesh with its boundaries set up from elsewhere.
            granular::scene::build_world(&grains, &mut |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
            flow.build().unwrap_or_else(|e| panic!("{e}"));
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_resolved_scene_loads_back_to_the_same_scene() {
    let files = coupled_examples().into_iter().chain([examples().join("dry_column.toml")]);
    for file in files {
        let scene = CoupledScene::load(&file).unwrap();
        let again = CoupledScene::from_text(&scene.resolved_toml(), "resolved.toml").unwrap_or_else(|e| panic!("{}: {e}\n{}", file.display(), scene.resolved_toml()));
        assert_eq!(again.name, scene.name);
        assert_eq!(again.coupling, scene.coupling);
        assert_eq!(again.grains.scene, with_absolute_packing(&scene));
        assert_eq!(again.flow.map(|f| f.scene), scene.flow.map(|f| f.scene));
    }
}

#[test]
fn the_settling_disk_reaches_its_terminal_velocity_before_the_floor() {
    let scene = CoupledScene::load(&examples().join("settling_disk.toml")).unwrap();
    let packing = Packing::read(&scene.grains.resolve(&scene.grains.scene.packing.as_ref().unwrap().file)).unwrap();
    let (grain, flow) = (&packing.grains[0], &scene.flow.as_ref().unwrap().scene);
    let r = grain.disks[0].radius;
    let area = std::f64::consts::PI * r * r;
    let g = -scene.grains.scene.gravity[1];
    let (rho_p, rho_f) = (scene.grains.scene.materials.grain_density, flow.fluid.density);
    let law = DragLaw { rho: rho_f, eta: flow.fluid.viscosity, exponent: DragExponent::DiFelice };
    // At porosity 1 (an upper bound on the speed and the relaxation time): u_t and the time
    // u_t / g' to reach it at the initial acceleration g' = (ρ_p − ρ_f V_p/A) g / ρ_p.
    let weight = (rho_p - rho_f * scene.coupling.volume_scale) * area * g;
    let u_t = law.terminal_slip(weight, 1.0, 2.0 * r);
    let tau = u_t * rho_p * area / weight;
    let max_time = scene.grains.scene.time.max_time;
    assert!(max_time >= 5.0 * tau, "max_time {max_time} s < 5 τ = {} s", 5.0 * tau);
    assert!(max_time <= 1.0);
    // Even at 1.5 u_t all along (the fluid it drags down with it), the disk stays off the floor.
    assert!(grain.position[1] - r - 1.5 * u_t * max_time > 0.0, "u_t = {u_t} m/s");
    assert!((0.15..0.25).contains(&u_t), "the header states u_t ≈ 0.19 m/s, found {u_t}");
}
