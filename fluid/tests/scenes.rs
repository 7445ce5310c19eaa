//! Fluid scene files: the example scenes are valid, the reference scene states the defaults, and
//! each class of error in a scene names the file, the key path and what was expected.

mod common;

use common::BASE;
use fluid::boundary::Condition;
use fluid::scene::{LoadedScene, SceneError, SceneFileError};
use std::path::{Path, PathBuf};

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn test_mesh(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/meshes").join(name)
}

/// BASE on the gmsh mesh of a rectangle with a circular hole (tests/meshes/hole_ascii.msh).
fn hole_scene() -> String {
    BASE.replace("rectangle = { width = 2.0, height = 1.0, nx = 16, ny = 8 }", &format!("file = {:?}", test_mesh("hole_ascii.msh").display().to_string()))
}

/// The fluid scenes of examples/ (the granular scenes there are checked by the granular crate).
const FLUID_SCENES: [&str; 5] = ["fluid_reference.toml", "cavity_re100.toml", "cavity_re1000.toml", "poiseuille.toml", "porous_channel.toml"];


/// Folder of one test, emptied.
fn scratch(test: &str) -> PathBuf {
    common::scratch("scenes", test)
}

/// Writes `text` as `DIR/scene.toml` of test `test`, and returns its path.
fn write_scene(test: &str, text: &str) -> PathBuf {
    let path = scratch(test).join("scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Loads and builds the scene; returns the error's message, which must name the scene file.
fn error_of(path: &Path) -> String {
    let result = LoadedScene::load(path).and_then(|loaded| loaded.build().map(|_| ()));
    let Err(error) = result else { panic!("{}: expected an error", path.display()) };
    let message = error.to_string();
    assert!(message.starts_with(&path.display().to_string()), "the message names the scene file: {message}");
    eprintln!("{message}");
    message
}

/// Each `(test, scene text, parts)`: the scene, written as the scene file of `test`, fails to
/// load or build with a message naming the file and containing each of `parts`.
fn assert_errors(cases: &[(&str, String, &[&str])]) {
    for (test, text, parts) in cases {
        assert_contains(&error_of(&write_scene(test, text)), parts);
    }
}

fn assert_contains(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(message.contains(part), "{message:?} should contain {part:?}");
    }
}

#[test]
fn every_example_scene_validates_and_builds() {
    for name in FLUID_SCENES {
        let path = examples().join(name);
        let loaded = LoadedScene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(loaded.name(), name.trim_end_matches(".toml"));
        let fluid = loaded.build().unwrap_or_else(|e| panic!("{e}"));
        assert!(!fluid.mesh.triangles.is_empty());
        // The resolved scene (DIR/scene.toml of a run) is a valid scene with the same values.
        let resolved = LoadedScene::from_text(&loaded.resolved_toml(), "resolved").unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(resolved.scene, loaded.scene, "{name}");
    }
}

#[test]
fn reference_scene_states_the_defaults() {
    // Resolving the reference scene must give the same values as resolving the same scene
    // without any optional key: the reference file documents exactly the defaults of the code.
    let reference = LoadedScene::load(&examples().join("fluid_reference.toml")).unwrap().scene;
    // The same scene without any optional key: the channel of BASE, unsteady, with a slip top.
    let minimal = format!("name = \"fluid_reference\"\n{}", BASE.replace("name = \"Top\"\ntype = \"no_slip\"", "name = \"Top\"\ntype = \"slip\"").replace("steady = true", "dt = 0.05\nend_time = 0.2"));
    let defaults = LoadedScene::from_text(&minimal, "minimal").unwrap().scene;
    assert_eq!(reference, defaults);
}

#[test]
fn example_scenes_set_what_they_describe() {
    let load = |name: &str| LoadedScene::load(&examples().join(name)).unwrap();
    for (name, n, eta) in [("cavity_re100.toml", 64, 0.01), ("cavity_re1000.toml", 128, 0.001)] {
        let s = load(name);
        let r = s.scene.mesh.rectangle.as_ref().unwrap();
        assert_eq!((r.width, r.height, r.nx, r.ny), (1.0, 1.0, n, n), "{name}");
        assert_eq!((s.scene.fluid.density, s.scene.fluid.viscosity, s.scene.time.steady), (1.0, eta, true), "{name}");
        let fluid = s.build().unwrap();
        let conditions = s.boundary_conditions(&fluid.mesh).unwrap();
        // The lid comes first, so that the walls after it take the corners.
        assert_eq!(conditions[0].condition, Condition::Velocity([1.0, 0.0]), "{name}");
        assert_eq!(conditions.len(), 4, "{name}");
    }
    let s = load("porous_channel.toml");
    let fluid = s.build().unwrap();
    for (x, &phi) in fluid.mesh.nodes.iter().zip(&fluid.phi) {
        let inside = x[0] >= 2.0 / 3.0 - 1e-12 && x[0] <= 4.0 / 3.0 + 1e-12;
        assert_eq!(phi, if inside { 0.5 } else { 1.0 }, "node at {x:?}");
    }
    assert_eq!((s.scene.time.dt, s.scene.time.end_time, s.scene.time.steady), (Some(0.05), Some(2.0), false));
}

#[test]
fn poiseuille_example_gives_the_parabola() {
    let loaded = LoadedScene::load(&examples().join("poiseuille.toml")).unwrap();
    let mut fluid = loaded.build().unwrap();
    let t = &loaded.scene.time;
    let (steps, steady) = fluid.solve_steady(t.initial_dt, t.max_dt, t.steady_tolerance, t.max_steps).unwrap();
    assert!(steady, "not steady after {steps} steps");
    for y in [0.1, 0.25, 0.5, 0.8] {
        let v = fluid.velocity_at([1.5, y]).unwrap();
        let exact = 4.0 * y * (1.0 - y);
        assert!((v[0] - exact).abs() < 5e-3 && v[1].abs() < 5e-3, "y = {y}: {v:?}, expected [{exact}, 0]");
    }
}

#[test]
fn default_name_is_the_file_stem_and_resolved_files_are_absolute() {
    let dir = scratch("stem");
    let mesh = dir.join("square8.msh");
    std::fs::copy(test_mesh("square8.msh"), &mesh).unwrap();
    let text = BASE.replace("rectangle = { width = 2.0, height = 1.0, nx = 16, ny = 8 }", "file = \"square8.msh\"");
    let path = dir.join("my_channel.toml");
    std::fs::write(&path, text).unwrap();
    let loaded = LoadedScene::load(&path).unwrap();
    assert_eq!(loaded.name(), "my_channel");
    let fluid = loaded.build().unwrap();
    assert_eq!(fluid.mesh.boundaries, ["Left", "Right", "Bottom", "Top"]);
    let resolved = LoadedScene::from_text(&loaded.resolved_toml(), "resolved").unwrap();
    let file = resolved.scene.mesh.file.unwrap();
    assert!(file.is_absolute() && file.ends_with("stem/square8.msh"), "{}", file.display());
}

#[test]
fn gmsh_mesh_with_default_boundary() {
    let text = hole_scene().replace("[fluid]", "default_boundary = \"no_slip\"\n[fluid]");
    // Only Left and Right are named; Bottom, Top and Cylinder take the default, first.
    let text = text.replace("[[boundary]]\nname = \"Bottom\"\ntype = \"no_slip\"\n\n[[boundary]]\nname = \"Top\"\ntype = \"no_slip\"\n\n", "");
    let loaded = LoadedScene::load(&write_scene("gmsh_default", &text)).unwrap();
    let fluid = loaded.build().unwrap();
    let conditions = loaded.boundary_conditions(&fluid.mesh).unwrap();
    let names: Vec<&str> = conditions.iter().map(|c| fluid.mesh.boundaries[c.boundary as usize].as_str()).collect();
    assert_eq!(names, ["Bottom", "Top", "Cylinder", "Left", "Right"]);
    assert_eq!(conditions[2].condition, Condition::Velocity([0.0, 0.0]));
    assert_eq!(conditions[4].condition, Condition::Open { pressure: 0.0, backflow: 1.0 });
}

#[test]
fn porosity_from_a_file_with_regions_over_it() {
    let dir = scratch("porosity_file");
    // 17 × 9 nodes; node i + 17 j at (i / 8, j / 8).
    let mut text = String::from("# porosity per node\n");
    for j in 0..9 {
        for i in 0..17 {
            text.push_str(&format!("{}\n", 0.9 - 0.01 * i as f64 - 0.02 * j as f64));
        }
        text.push('\n');
    }
    std::fs::write(dir.join("phi.txt"), text).unwrap();
    let scene = BASE.replace("[time]", "[porosity]\nfile = \"phi.txt\"\nregions = [{ x = [0.0, 0.25], y = [0.0, 1.0], value = 0.4 }]\n\n[time]");
    std::fs::write(dir.join("scene.toml"), scene).unwrap();
    let loaded = LoadedScene::load(&dir.join("scene.toml")).unwrap();
    assert_eq!(loaded.scene.porosity.value, None);
    let fluid = loaded.build().unwrap();
    assert_eq!(fluid.phi.len(), 153);
    for j in 0..9 {
        for i in 0..17 {
            let expected = if i <= 2 { 0.4 } else { 0.9 - 0.01 * i as f64 - 0.02 * j as f64 };
            assert_eq!(fluid.phi[i + 17 * j], expected, "node ({i}, {j})");
        }
    }
    assert_eq!(fluid.phi_old, fluid.phi);
}

// ---- one test per class of error ----

#[test]
fn unknown_key() {
    assert_errors(&[
        ("unknown_key", BASE.replace("viscosity = 0.1", "viscosity = 0.1\ncolour = \"blue\""), &["key `fluid.colour`", "unknown field `colour`", "expected one of `density`, `viscosity`, `advection`", "line 5"]),
        ("unknown_top_key", format!("steps = 3\n{BASE}"), &["key `steps`", "unknown field `steps`", "line 1"]),
        ("unknown_boundary_key", BASE.replace("max_velocity = 1.0", "max_velocity = 1.0\nspeed = 2.0"), &["key `boundary[2].speed`", "unknown field `speed`"]),
    ]);
}

#[test]
fn missing_key() {
    assert_errors(&[
        ("missing_key", BASE.replace("viscosity = 0.1\n", ""), &["key `fluid`", "missing field `viscosity`"]),
        ("missing_section", BASE.replace("[time]\nsteady = true\n", ""), &["key `(top level)`", "missing field `time`"]),
        ("missing_rectangle_key", BASE.replace("nx = 16, ", ""), &["key `mesh.rectangle`", "missing field `nx`"]),
        ("missing_parameter", BASE.replace("max_velocity = 1.0\n", ""), &["key `boundary[2].max_velocity`", "expected `max_velocity` in a parabolic boundary, found nothing"]),
    ]);
}

#[test]
fn wrong_type() {
    assert_errors(&[
        ("wrong_type", BASE.replace("density = 1.0", "density = \"heavy\""), &["key `fluid.density`", "invalid type: string \"heavy\", expected f64", "line 3"]),
        ("wrong_type_nx", BASE.replace("nx = 16", "nx = -4"), &["key `mesh.rectangle.nx`", "expected usize"]),
        ("wrong_boundary_type", BASE.replace("type = \"open\"", "type = \"outflow\""), &["key `boundary[3].type`", "unknown variant `outflow`", "`velocity`, `no_slip`, `parabolic`, `slip`, `open`"]),
        ("wrong_newton_mode", BASE.replace("[time]", "[newton]\niterations = \"many\"\n[time]"), &["key `newton.iterations`", "unknown variant `many`", "expected `one` or `converge`"]),
        ("wrong_gravity", format!("gravity = [0.0]\n{BASE}"), &["key `gravity`", "expected an array of length 2"]),
        ("syntax", BASE.replace("density = 1.0", "density = = 1.0"), &["line 3"]),
    ]);
}

#[test]
fn values_out_of_range() {
    let jacobian_reuse = |value: &str| BASE.replace("[time]", &format!("[newton]\njacobian_reuse = {value}\n[time]"));
    assert_errors(&[
        // Density and viscosity: finite and > 0.
        ("negative_density", BASE.replace("density = 1.0", "density = -1.0"), &["key `fluid.density`: expected a finite value > 0, found -1"]),
        ("zero_viscosity", BASE.replace("viscosity = 0.1", "viscosity = 0.0"), &["key `fluid.viscosity`: expected a finite value > 0, found 0"]),
        ("negative_viscosity", BASE.replace("viscosity = 0.1", "viscosity = -0.1"), &["key `fluid.viscosity`: expected a finite value > 0, found -0.1"]),
        ("infinite_density", BASE.replace("density = 1.0", "density = inf"), &["key `fluid.density`: expected a finite value > 0, found inf"]),
        // Porosity: in (0, 1], as a value or in regions, and a value or a file, not both.
        ("porosity_value", BASE.replace("[time]", "[porosity]\nvalue = 1.5\n[time]"), &["key `porosity.value`: expected a porosity in (0, 1], found 1.5"]),
        ("porosity_zero", BASE.replace("[time]", "[porosity]\nvalue = 0.0\n[time]"), &["key `porosity.value`: expected a porosity in (0, 1], found 0"]),
        ("porosity_region", BASE.replace("[time]", "[porosity]\nregions = [{ x = [0.0, 1.0], y = [0.0, 1.0], value = -0.2 }]\n[time]"), &["key `porosity.regions[0].value`: expected a porosity in (0, 1], found -0.2"]),
        ("porosity_region_bounds", BASE.replace("[time]", "[porosity]\nregions = [{ x = [1.0, 0.0], y = [0.0, 1.0], value = 0.5 }]\n[time]"), &["key `porosity.regions[0].x`: expected an interval [min, max] with min <= max, found [1, 0]"]),
        ("porosity_both", BASE.replace("[time]", "[porosity]\nvalue = 0.5\nfile = \"phi.txt\"\n[time]"), &["key `porosity`: expected either a uniform `value` or a `file`, not both, found both"]),
        // The Jacobian's reuse threshold: a contraction factor in [0, 1).
        ("jacobian_reuse_one", jacobian_reuse("1.0"), &["key `newton.jacobian_reuse`: expected a contraction factor in [0, 1)", "found 1"]),
        ("jacobian_reuse_negative", jacobian_reuse("-0.1"), &["key `newton.jacobian_reuse`: expected a contraction factor in [0, 1)", "found -0.1"]),
        ("jacobian_reuse_nan", jacobian_reuse("nan"), &["key `newton.jacobian_reuse`: expected a contraction factor in [0, 1)", "found NaN"]),
    ]);
}

#[test]
fn porosity_file_errors_name_the_file_and_line() {
    // Values out of range, and the wrong count, named by line and file.
    let path = write_scene("porosity_file", &BASE.replace("[time]", "[porosity]\nfile = \"phi.txt\"\n[time]"));
    let phi = path.with_file_name("phi.txt");
    std::fs::write(&phi, "0.5\n0.5\n1.2\n").unwrap();
    assert_contains(&error_of(&path), &["key `porosity.file`", &phi.display().to_string(), "line 3: expected a porosity in (0, 1], found 1.2"]);
    std::fs::write(&phi, "0.5\n0.5\n").unwrap();
    assert_contains(&error_of(&path), &["key `porosity.file`", "expected 153 values (one per mesh node), found 2"]);
    std::fs::remove_file(&phi).unwrap();
    assert_contains(&error_of(&path), &["key `porosity.file`", &phi.display().to_string(), "cannot read the porosity file"]);
}

#[test]
fn unknown_boundary_name() {
    let hole = hole_scene();
    assert_errors(&[
        ("unknown_boundary", BASE.replace("name = \"Top\"", "name = \"Lid\""), &["key `boundary[1].name`: expected one of the mesh's boundaries \"Left\", \"Right\", \"Bottom\", \"Top\", found \"Lid\""]),
        ("unknown_boundary_gmsh", hole.replace("name = \"Top\"", "name = \"Hole\""), &["key `boundary[1].name`", "\"Bottom\", \"Right\", \"Top\", \"Left\", \"Cylinder\"", "found \"Hole\""]),
        // Every boundary needs a condition unless default_boundary is given.
        ("uncovered_boundary", hole, &["key `boundary`", "default_boundary = \"no_slip\"", "found no entry for \"Cylinder\""]),
        ("duplicate_boundary", BASE.replace("name = \"Top\"", "name = \"Bottom\""), &["key `boundary[1].name`: expected one entry per boundary (boundary[0] already names it), found \"Bottom\""]),
        ("wrong_parameter", BASE.replace("type = \"no_slip\"", "type = \"no_slip\"\nvalue = [1.0, 0.0]"), &["key `boundary[0].value`: expected no `value` in a no_slip boundary, found [1, 0]"]),
        ("default_boundary_value", format!("default_boundary = \"open\"\n{BASE}"), &["key `default_boundary`", "unknown variant `open`", "expected `no_slip` or `slip`"]),
    ]);
}

#[test]
fn backflow_out_of_range_or_on_a_wall() {
    let open = "type = \"open\"";
    assert_errors(&[
        ("backflow_negative", BASE.replace(open, &format!("{open}\nbackflow = -0.5")), &["key `boundary[3].backflow`: expected a finite backflow coefficient >= 0", "found -0.5"]),
        ("backflow_nan", BASE.replace(open, &format!("{open}\nbackflow = nan")), &["key `boundary[3].backflow`", "found NaN"]),
        ("backflow_on_a_wall", BASE.replace("type = \"no_slip\"", "type = \"no_slip\"\nbackflow = 1.0"), &["key `boundary[0].backflow`: expected no `backflow` in a no_slip boundary, found 1"]),
    ]);
}

#[test]
fn both_rectangle_and_file() {
    assert_errors(&[
        ("both_meshes", BASE.replace("nx = 16, ny = 8 }", "nx = 16, ny = 8 }\nfile = \"mesh.msh\""), &["key `mesh`: expected either `rectangle` or `file`, not both, found both"]),
        ("no_mesh", BASE.replace("rectangle = { width = 2.0, height = 1.0, nx = 16, ny = 8 }", ""), &["key `mesh`", "found neither"]),
        ("zero_cells", BASE.replace("nx = 16", "nx = 0"), &["key `mesh.rectangle.nx`: expected an integer >= 1, found 0"]),
        ("too_many_cells", BASE.replace("nx = 16, ny = 8", "nx = 100000, ny = 100000"), &["key `mesh.rectangle`: expected at most 1000000 cells"]),
    ]);
}

#[test]
fn missing_mesh_file() {
    let path = write_scene("missing_mesh", &BASE.replace("rectangle = { width = 2.0, height = 1.0, nx = 16, ny = 8 }", "file = \"nowhere.msh\""));
    let mesh = path.with_file_name("nowhere.msh");
    assert_contains(&error_of(&path), &["key `mesh.file`", "cannot read mesh file", &mesh.display().to_string()]);
}

#[test]
fn bad_gmsh_mesh_file() {
    let path = write_scene("bad_mesh", &BASE.replace("rectangle = { width = 2.0, height = 1.0, nx = 16, ny = 8 }", "file = \"square8.msh\""));
    let mesh = path.with_file_name("square8.msh");
    let good = std::fs::read_to_string(test_mesh("square8.msh")).unwrap();
    // A corrupted node coordinate.
    let (line, text) = good.lines().enumerate().find(|(_, l)| l.starts_with("0.5 0.5 0")).expect("a node at the centre");
    std::fs::write(&mesh, good.replacen(text, "0.5 zero 0", 1)).unwrap();
    let m = error_of(&path);
    assert_contains(&m, &["key `mesh.file`", &mesh.display().to_string(), "$Nodes", &format!("line {}", line + 1), "zero"]);
    // A truncated file.
    std::fs::write(&mesh, &good[..good.len() / 2]).unwrap();
    assert_contains(&error_of(&path), &["key `mesh.file`", &mesh.display().to_string(), "expected"]);
    // Another format version.
    std::fs::write(&mesh, good.replacen("4.1 0 8", "2.2 0 8", 1)).unwrap();
    assert_contains(&error_of(&path), &["key `mesh.file`", "version 2.2 is not supported; expected version 4.1"]);
}

#[test]
fn unsteady_without_end_time() {
    let path = write_scene("no_end_time", &BASE.replace("steady = true", "steady = false\ndt = 0.1"));
    assert_contains(&error_of(&path), &["key `time.end_time`: expected an end time (s) > 0: required unless time.steady = true, found nothing"]);
    // Without time.dt an unsteady scene loads (a coupled fluid is given each step's dt), and only
    // a standalone run refuses it.
    let path = write_scene("no_dt", &BASE.replace("steady = true", "end_time = 1.0"));
    let loaded = LoadedScene::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let message = loaded.scene.time_step(&path).unwrap_err().to_string();
    assert_contains(&message, &["key `time.dt`: expected a time step (s) > 0: required by `fluid run` unless time.steady = true", "found nothing"]);
    assert_errors(&[
        ("negative_dt", BASE.replace("steady = true", "dt = -0.1\nend_time = 1.0"), &["key `time.dt`: expected a finite value > 0, found -0.1"]),
        ("steady_with_dt", BASE.replace("steady = true", "steady = true\ndt = 0.1"), &["key `time.dt`: expected no time.dt or time.end_time in a steady run"]),
        ("steady_one_newton", BASE.replace("[time]", "[newton]\niterations = \"one\"\n[time]"), &["key `newton.iterations`: expected \"converge\" in a steady run"]),
        ("max_dt", BASE.replace("steady = true", "steady = true\ninitial_dt = 1.0\nmax_dt = 0.5"), &["key `time.max_dt`: expected a value >= time.initial_dt = 1, found 0.5"]),
    ]);
}

#[test]
fn unreadable_scene_file() {
    let path = scratch("unreadable").join("absent.toml");
    let Err(e) = LoadedScene::load(&path) else { panic!("expected an error") };
    assert!(matches!(e, SceneError::File(SceneFileError::Read { .. })));
    assert_contains(&e.to_string(), &[&path.display().to_string(), "cannot read the scene file"]);
}

#[test]
fn setup_errors_name_the_boundary() {
    // A slip condition needs a straight, axis-aligned boundary: the cylinder is not one.
    let text = hole_scene().replace("[fluid]", "default_boundary = \"slip\"\n[fluid]");
    let path = write_scene("slip_cylinder", &text);
    assert_contains(&error_of(&path), &["cannot set up the fluid solver", "boundary `Cylinder`: a slip boundary must be a straight, axis-aligned line"]);
}
