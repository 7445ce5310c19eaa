//! The `fluid` binary: a small Poiseuille run and its outputs (read back with vtkio and with
//! VTK's own reader), an unsteady run with frames at an interval, a run that fails part-way, and
//! bad input.

mod common;
#[path = "../../tests/support/vtk_check.rs"]
mod vtk_check;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use vtkio::model::{Attribute, CellType, DataSet, UnstructuredGridPiece, VertexNumbers, Vtk};

/// Poiseuille channel 2 × 1 on 16 × 8 cells: 17 × 9 nodes, 256 triangles.
/// The small steady Poiseuille scene of the tests, named.
fn poiseuille() -> String {
    format!("name = \"small_poiseuille\"\n{}", common::BASE)
}

const NODES: usize = 17 * 9;
const TRIANGLES: usize = 2 * 16 * 8;

/// Folder of one test, emptied.
fn scratch(test: &str) -> PathBuf {
    common::scratch("cli", test)
}

fn fluid(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluid")).args(args).current_dir(cwd).output().expect("the fluid binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `scene_text` as `DIR/scene.toml` into `DIR/out`; returns (DIR/out, output).
fn run_scene(test: &str, scene_text: &str) -> (PathBuf, Output) {
    let dir = scratch(test);
    std::fs::write(dir.join("scene.toml"), scene_text).unwrap();
    let out = dir.join("out");
    let output = fluid(&["run", "scene.toml", "--out", out.to_str().unwrap(), "--quiet"], &dir);
    (out, output)
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("summary.json parses")
}

/// (timestep, file) of each data set of a PVD collection, in file order.
fn collection(path: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(path).expect("pvd");
    assert!(text.contains("<VTKFile type=\"Collection\"") && text.trim_end().ends_with("</VTKFile>"), "{text}");
    let attr = |tag: &str, key: &str| -> String {
        let start = tag.find(&format!("{key}=\"")).expect(key) + key.len() + 2;
        tag[start..].split('"').next().expect(key).to_owned()
    };
    text.split("<DataSet ").skip(1).map(|tag| (attr(tag, "timestep").parse().expect("timestep"), attr(tag, "file"))).collect()
}

fn piece(path: &Path) -> UnstructuredGridPiece {
    let vtk = Vtk::import(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else { panic!("{}: not an UnstructuredGrid", path.display()) };
    vtk_check::inline_piece(path, pieces)
}

/// Checks one frame: the mesh's points and triangles, and the four point arrays.
fn check_frame(path: &Path, nodes: usize, triangles: usize) -> UnstructuredGridPiece {
    let p = piece(path);
    assert_eq!(p.num_points(), nodes, "{}", path.display());
    assert_eq!(p.cells.types.len(), triangles);
    assert!(p.cells.types.iter().all(|&t| t == CellType::Triangle));
    let VertexNumbers::XML { connectivity, offsets } = &p.cells.cell_verts else { panic!("XML cell vertices") };
    assert_eq!(offsets.len(), triangles);
    assert_eq!(connectivity.len(), 3 * triangles);
    assert!(connectivity.iter().all(|&i| (i as usize) < nodes));
    let arrays: Vec<(String, usize, usize)> = p
        .data
        .point
        .iter()
        .map(|a| match a {
            Attribute::DataArray(d) => (d.name.clone(), d.num_comp(), d.data.len()),
            Attribute::Field { name, .. } => (name.clone(), 0, 0),
        })
        .collect();
    let expected = [("velocity", 3), ("interstitial_velocity", 3), ("pressure", 1), ("porosity", 1)].map(|(n, c)| (n.to_string(), c, c * nodes));
    assert_eq!(arrays, expected, "{}", path.display());
    p
}

fn point_array(p: &UnstructuredGridPiece, name: &str) -> Vec<f64> {
    p.data
        .point
        .iter()
        .find_map(|a| match a {
            Attribute::DataArray(d) if d.name == name => d.data.clone().cast_into(),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no array {name}"))
}

fn no_temporary_files(dir: &Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.ends_with(".tmp"), "{name} left in {}", dir.display());
    }
}

#[test]
fn poiseuille_run_writes_its_outputs() {
    let (out, output) = run_scene("poiseuille", &poiseuille());
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    let stdout = text(&output.stdout);
    assert!(stdout.contains("small_poiseuille: steady after"), "{stdout}");
    assert!(stdout.contains(&format!("{NODES} nodes, {TRIANGLES} triangles")), "{stdout}");

    let s = summary(&out);
    assert_eq!(s["scene"], "small_poiseuille");
    assert_eq!(s["status"], "steady");
    assert_eq!(s["mesh"]["nodes"], NODES);
    assert_eq!(s["mesh"]["triangles"], TRIANGLES);
    assert_eq!(s["mesh"]["unknowns"], 3 * NODES);
    assert!(s["mesh"]["nonzeros"].as_u64().unwrap() > 9 * NODES as u64);
    assert!(s["steps"].as_u64().unwrap() >= 1);
    assert!(s["newton_iterations"].as_u64().unwrap() >= s["steps"].as_u64().unwrap());
    let jacobians = s["jacobians"].as_u64().unwrap();
    assert!(jacobians >= 1 && jacobians <= s["newton_iterations"].as_u64().unwrap(), "{jacobians} Jacobians");
    assert!(s["final_residual"].as_f64().unwrap() < 1e-8);
    assert!(s["per_step_max"]["newton_iterations"].as_u64().unwrap() >= 1);
    assert_eq!(s["steady"]["reached"], true);
    assert!(s["steady"]["steps"].as_u64().unwrap() >= s["steps"].as_u64().unwrap());
    for key in ["assembly", "linear_solve", "total"] {
        assert!(s["wall_seconds"][key].as_f64().unwrap() > 0.0, "wall_seconds.{key}");
    }
    assert_eq!(s["frames"], 2);

    // The resolved scene is a valid scene.
    let resolved = fluid::scene::LoadedScene::load(&out.join("scene.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(resolved.scene.name.as_deref(), Some("small_poiseuille"));
    assert_eq!(resolved.scene.time.max_steps, 500);

    // Steady: the first (at rest) and last (steady) frames.
    let vtk = out.join("vtk");
    let sets = collection(&vtk.join("fluid.pvd"));
    let files: Vec<&str> = sets.iter().map(|s| s.1.as_str()).collect();
    assert_eq!(files, ["fluid_000000.vtu", "fluid_000001.vtu"]);
    assert!(sets[0].0 == 0.0 && sets[1].0 > 0.0, "{sets:?}");
    let first = check_frame(&vtk.join(&sets[0].1), NODES, TRIANGLES);
    let last = check_frame(&vtk.join(&sets[1].1), NODES, TRIANGLES);
    no_temporary_files(&out);
    no_temporary_files(&vtk);

    // At rest in the interior, parabolic at the inlet; steady: the parabola everywhere, with
    // φ = 1 (interstitial = superficial velocity), and dp/dx = −8 η U / H² = −0.8 Pa/m on the
    // centre line (within the error of this coarse mesh: 0.02 m/s and 3% measured).
    let points: Vec<f64> = first.points.clone().cast_into().unwrap();
    assert!(points.chunks(3).all(|x| x[2] == 0.0));
    let v0 = point_array(&first, "velocity");
    let v = point_array(&last, "velocity");
    let u = point_array(&last, "interstitial_velocity");
    let p = point_array(&last, "pressure");
    assert_eq!(point_array(&last, "porosity"), vec![1.0; NODES]);
    assert_eq!(u, v);
    let mut centre = Vec::new();
    for (n, x) in points.chunks(3).enumerate() {
        let exact = 4.0 * x[1] * (1.0 - x[1]);
        if x[0] > 0.0 {
            assert_eq!(v0[3 * n], 0.0);
        }
        assert!((v[3 * n] - exact).abs() < 0.05 && v[3 * n + 1].abs() < 0.05 && v[3 * n + 2] == 0.0, "node {n} at {x:?}: {:?}", &v[3 * n..3 * n + 3]);
        if (x[1] - 0.5).abs() < 1e-12 {
            centre.push((x[0], p[n]));
        }
    }
    let at = |x: f64| centre.iter().find(|c| (c.0 - x).abs() < 1e-12).expect("centre-line node").1;
    let gradient = at(1.5) - at(0.5);
    assert!((gradient + 0.8).abs() < 0.05, "dp/dx = {gradient}");
    assert!(at(2.0).abs() < 0.05, "outlet pressure {}", at(2.0));
}

#[test]
fn unsteady_run_writes_frames_at_the_interval() {
    let scene = poiseuille().replace("steady = true", "dt = 0.05\nend_time = 0.3\n\n[porosity]\nregions = [{ x = [0.5, 1.0], y = [0.0, 1.0], value = 0.5 }]\n\n[output]\ninterval = 0.1");
    let (out, output) = run_scene("unsteady", &scene);
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    let s = summary(&out);
    assert_eq!(s["status"], "completed");
    assert_eq!(s["steps"], 6);
    assert!((s["simulated_time"].as_f64().unwrap() - 0.3).abs() < 1e-12);
    assert!(s.get("steady").is_none());
    let sets = collection(&out.join("vtk/fluid.pvd"));
    let times: Vec<f64> = sets.iter().map(|s| s.0).collect();
    assert_eq!(times.len(), 4, "{times:?}");
    for (t, expected) in times.iter().zip([0.0, 0.1, 0.2, 0.3]) {
        assert!((t - expected).abs() < 1e-9, "{times:?}");
    }
    assert_eq!(s["frames"], 4);
    let last = check_frame(&out.join("vtk").join(&sets[3].1), NODES, TRIANGLES);
    let (v, u, phi) = (point_array(&last, "velocity"), point_array(&last, "interstitial_velocity"), point_array(&last, "porosity"));
    assert!(phi.contains(&0.5) && phi.contains(&1.0));
    for n in 0..NODES {
        for c in 0..3 {
            assert!((u[3 * n + c] - v[3 * n + c] / phi[n]).abs() <= 1e-15 * u[3 * n + c].abs().max(1.0));
        }
    }

    // A later run into the same folder replaces the series: no stale frame is left behind.
    let dir = out.parent().unwrap();
    std::fs::write(dir.join("steady.toml"), poiseuille()).unwrap();
    std::fs::write(out.join("vtk/notes.txt"), "kept").unwrap();
    let output = fluid(&["run", "steady.toml", "--out", "out", "--quiet"], dir);
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    let mut listing: Vec<String> = std::fs::read_dir(out.join("vtk")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    listing.sort();
    assert_eq!(listing, ["fluid.pvd", "fluid_000000.vtu", "fluid_000001.vtu", "notes.txt"]);
}

#[test]
fn default_output_folder_is_out_slash_name() {
    let dir = scratch("default_out");
    std::fs::write(dir.join("channel.toml"), poiseuille().replace("name = \"small_poiseuille\"\n", "")).unwrap();
    let output = fluid(&["run", "channel.toml", "--quiet"], &dir);
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    assert!(dir.join("out/channel/summary.json").is_file());
    assert!(dir.join("out/channel/vtk/fluid.pvd").is_file());
    assert!(text(&output.stdout).contains("outputs in out/channel"));
}

#[test]
fn a_run_that_breaks_down_keeps_its_outputs() {
    // A prescribed velocity of 1e300 m/s overflows the residual at the first step.
    let scene = poiseuille().replace("max_velocity = 1.0", "max_velocity = 1e300").replace("steady = true", "dt = 0.1\nend_time = 1.0");
    let (out, output) = run_scene("breakdown", &scene);
    assert_eq!(output.status.code(), Some(1));
    let stderr = text(&output.stderr);
    assert!(stderr.starts_with("error: run failed at t = 0 s: "), "{stderr}");
    assert!(stderr.contains(&format!("outputs so far are in {}", out.display())), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let s = summary(&out);
    let status = s["status"].as_str().unwrap();
    assert!(status.starts_with("failed: "), "{status}");
    assert_eq!(s["steps"], 0);
    assert_eq!(s["frames"], 1);
    assert_eq!(collection(&out.join("vtk/fluid.pvd")).len(), 1);
    check_frame(&out.join("vtk/fluid_000000.vtu"), NODES, TRIANGLES);
}

#[test]
fn a_coupled_fluid_whose_coupler_never_starts_the_run_says_so_in_its_summary() {
    // READY goes out, no coupler answers: the wait for START times out (0.3 s), the process
    // exits with 1, and summary.json records the failure (no step, no frame).
    let dir = scratch("no_start");
    std::fs::write(dir.join("scene.toml"), poiseuille().replace("steady = true", "end_time = 1.0")).unwrap();
    let (run, out) = (format!("cli-no-start-{}", std::process::id()), dir.join("out"));
    let output = fluid(&["couple", "--run", &run, "--scene", "scene.toml", "--out", out.to_str().unwrap(), "--startup-timeout", "0.3"], &dir);
    assert_eq!(output.status.code(), Some(1), "{}", text(&output.stderr));
    let s = summary(&out);
    let status = s["status"].as_str().unwrap();
    assert!(status.starts_with("failed: ") && status.contains("START"), "{status}");
    assert_eq!((s["steps"].as_u64(), s["frames"].as_u64()), (Some(0), Some(0)));
}

#[test]
fn a_coupled_fluid_scene_with_its_own_time_step_is_refused() {
    // The coupled step has one source, the STEP command: a `time.dt` in the scene would be ignored.
    let dir = scratch("coupled_dt");
    std::fs::write(dir.join("scene.toml"), poiseuille().replace("steady = true", "dt = 0.1\nend_time = 1.0")).unwrap();
    let run = format!("cli-coupled-dt-{}", std::process::id());
    let output = fluid(&["couple", "--run", &run, "--scene", "scene.toml", "--out", dir.join("out").to_str().unwrap(), "--startup-timeout", "0.3"], &dir);
    assert_eq!(output.status.code(), Some(1), "{}", text(&output.stderr));
    let stderr = text(&output.stderr);
    assert!(stderr.contains("scene.toml") && stderr.contains("key `time.dt`") && stderr.contains("[coupling] dt"), "{stderr}");
}

#[test]
fn bad_scenes_exit_with_1_and_a_message() {
    let (out, output) = run_scene("bad_scene", &poiseuille().replace("viscosity = 0.1", "viscosity = -0.1"));
    assert_eq!(output.status.code(), Some(1));
    let stderr = text(&output.stderr);
    assert_eq!(stderr.trim_end(), "error: scene.toml: key `fluid.viscosity`: expected a finite value > 0, found -0.1");
    assert!(!out.exists(), "no output folder for a scene that does not load");

    let (_, output) = run_scene("unknown_boundary", &poiseuille().replace("name = \"Top\"", "name = \"Lid\""));
    assert_eq!(output.status.code(), Some(1));
    let stderr = text(&output.stderr);
    assert!(stderr.starts_with("error: scene.toml: key `boundary[1].name`: expected one of the mesh's boundaries"), "{stderr}");

    let (out, output) = run_scene("no_dt", &poiseuille().replace("steady = true", "end_time = 1.0"));
    assert_eq!(output.status.code(), Some(1));
    let stderr = text(&output.stderr);
    assert!(stderr.starts_with("error: scene.toml: key `time.dt`: expected a time step (s) > 0: required by `fluid run`"), "{stderr}");
    assert!(!out.exists(), "no output folder for a scene that cannot run");

    let (_, output) = run_scene("syntax", "[fluid\ndensity = 1");
    assert_eq!(output.status.code(), Some(1));
    assert!(text(&output.stderr).starts_with("error: scene.toml: "), "{}", text(&output.stderr));

    let dir = scratch("missing_scene");
    let output = fluid(&["run", "absent.toml"], &dir);
    assert_eq!(output.status.code(), Some(1));
    assert!(text(&output.stderr).starts_with("error: absent.toml: cannot read the scene file"), "{}", text(&output.stderr));

    let output = fluid(&["run"], &dir);
    assert_eq!(output.status.code(), Some(1));
    assert!(text(&output.stderr).starts_with("error: "), "{}", text(&output.stderr));
    for output in [fluid(&["run", "absent.toml"], &dir), fluid(&["frobnicate"], &dir)] {
        assert!(!text(&output.stderr).contains("panicked"));
    }
    assert!(fluid(&["--help"], &dir).status.success());
}

/// Reads each .vtu with VTK's reader (`vtk_check::run_pyvtk`): argv = directory, points, cells, then the
/// files, which fluid.pvd must list; each has triangles and the four point arrays.
const PYVTK_CHECK: &str = r#"
directory, points, cells, files = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
for name in files:
    out = read(directory, name, points, cells)
    assert all(out.GetCellType(c) == 5 for c in range(cells)), name
    data = out.GetPointData()
    for array, components in (("velocity", 3), ("interstitial_velocity", 3), ("pressure", 1), ("porosity", 1)):
        a = data.GetArray(array)
        assert a is not None and a.GetNumberOfComponents() == components and a.GetNumberOfTuples() == points, (name, array)
listed = [d.get("file") for d in ET.parse(directory + "/fluid.pvd").getroot().iter("DataSet")]
assert listed == files, (listed, files)
"#;

#[test]
fn vtk_own_reader_reads_every_frame() {
    if !vtk_check::pyvtk_available() {
        return;
    }
    let scene = poiseuille().replace("steady = true", "dt = 0.1\nend_time = 0.3\n\n[output]\ninterval = 0.1");
    let (out, output) = run_scene("pyvtk", &scene);
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    let vtk = out.join("vtk");
    let files: Vec<String> = collection(&vtk.join("fluid.pvd")).into_iter().map(|s| s.1).collect();
    assert_eq!(files.len(), 4);
    let mut args = vec![vtk.display().to_string(), NODES.to_string(), TRIANGLES.to_string()];
    args.extend(files);
    vtk_check::run_pyvtk(PYVTK_CHECK, &args);
}
