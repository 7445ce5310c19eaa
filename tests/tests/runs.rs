//! Whole dry runs of the tiny column scene through the `granular` binary: the files a run
//! writes, determinism, reuse of a settled packing, and the default output folder.

use integration::{granular_run, list_files, read, scene_path, tiny_column_text, tiny_packing_scene, TempDir};
use serde_json::Value;
use std::path::Path;

/// `value[a][b]...` for the dotted path `key`, failing the test with the path if it is absent.
fn get<'a>(value: &'a Value, key: &str) -> &'a Value {
    key.split('.').fold(value, |v, k| v.get(k).unwrap_or_else(|| panic!("summary.json has no key `{key}` (at `{k}`):\n{value:#}")))
}

fn number(value: &Value, key: &str) -> f64 {
    get(value, key).as_f64().unwrap_or_else(|| panic!("`{key}` is not a number: {}", get(value, key)))
}

fn parse_json(path: &Path) -> Value {
    serde_json::from_str(&read(path)).unwrap_or_else(|e| panic!("{} is not valid JSON: {e}", path.display()))
}

/// summary.json without its wall-clock figures, the only part of a run allowed to vary.
fn summary_without_wall_seconds(dir: &Path) -> Value {
    let mut summary = parse_json(&dir.join("summary.json"));
    let removed = summary.as_object_mut().expect("summary.json is an object").remove("wall_seconds");
    assert!(removed.is_some(), "summary.json has no wall_seconds");
    summary
}

/// Names of the `file="..."` entries of a PVD collection.
fn pvd_files(pvd: &str) -> Vec<String> {
    pvd.split("file=\"").skip(1).map(|rest| rest.split('"').next().expect("a closing quote").to_string()).collect()
}

/// Runs the tiny column scene into `out`.
fn run_tiny_column(out: &Path) -> Value {
    granular_run(&scene_path("tiny_column.toml"), Some(out), None).assert_success().assert_no_panic();
    parse_json(&out.join("summary.json"))
}

#[test]
fn tiny_column_run_writes_every_output() {
    let dir = TempDir::new("tiny_run");
    let out = dir.join("out");
    let output = granular_run(&scene_path("tiny_column.toml"), Some(&out), None);
    output.assert_success().assert_no_panic();
    assert!(output.stdout.contains("tiny_column"), "the printed summary does not name the scene:\n{}", output.stdout);

    // scene.toml: the scene with every default filled in.
    let scene: toml::Table = read(&out.join("scene.toml")).parse().expect("scene.toml is valid TOML");
    let table = |name: &str| scene.get(name).and_then(|v| v.as_table()).unwrap_or_else(|| panic!("scene.toml has no [{name}]:\n{scene}"));
    assert_eq!(table("solver").get("tolerance").and_then(|v| v.as_float()), Some(1e-6), "default solver.tolerance");
    assert_eq!(table("solver").get("method").and_then(|v| v.as_str()), Some("queue"), "default solver.method");
    assert_eq!(table("time").get("dt").and_then(|v| v.as_float()), Some(1e-3), "default time.dt");
    assert_eq!(table("time").get("max_time").and_then(|v| v.as_float()), Some(0.3), "time.max_time from the scene");
    assert_eq!(table("column").get("polydispersity").and_then(|v| v.as_float()), Some(0.0), "default column.polydispersity");
    assert_eq!(table("gate").get("lift_velocity").and_then(|v| v.as_float()), Some(0.0), "default gate.lift_velocity");
    assert_eq!(scene.get("name").and_then(|v| v.as_str()), Some("tiny_column"), "name defaults to the file stem");
    assert!(scene.get("gravity").and_then(|v| v.as_array()).is_some(), "default gravity");

    // summary.json.
    let summary = parse_json(&out.join("summary.json"));
    let n_grains = get(&summary, "n_grains").as_u64().expect("n_grains is an integer");
    let n_disks = get(&summary, "n_disks").as_u64().expect("n_disks is an integer");
    assert!(n_grains >= 5, "too few grains: {n_grains}");
    assert_eq!(n_disks, 3 * n_grains, "grains of 3 disks");
    for key in ["R_i", "R_f", "R_star", "final_height", "simulated_time", "steps", "wall_seconds.preparation", "wall_seconds.collapse", "solver.local_solves", "solver.unconverged_sub_steps"] {
        let v = number(&summary, key);
        assert!(v.is_finite(), "`{key}` = {v} is not finite");
    }
    assert!((number(&summary, "R_i") - 0.02).abs() < 1e-12, "R_i is the column width");
    let r_star = number(&summary, "R_star");
    assert!(r_star.is_finite() && r_star > 0.0, "R_star = {r_star}");
    assert!(number(&summary, "final_height") > 0.0);
    let t = number(&summary, "simulated_time");
    assert!(t > 0.0 && t <= 0.3 + 1e-9, "simulated_time = {t} beyond time.max_time");
    assert!(get(&summary, "steps").as_u64().expect("steps is an integer") >= 1);
    assert!(number(&summary, "wall_seconds.preparation") > 0.0, "a prepared column takes preparation time");
    assert!(number(&summary, "wall_seconds.collapse") >= 0.0);
    assert!(get(&summary, "solver.local_solves").as_u64().expect("an integer") > 0);
    get(&summary, "solver.unconverged_sub_steps").as_u64().expect("an integer");

    // The final orientation density integrates to 1 over its bins.
    for which in ["initial", "final"] {
        let edges: Vec<f64> = get(&summary, &format!("orientation.{which}.edges")).as_array().expect("edges").iter().map(|v| v.as_f64().expect("an edge")).collect();
        let density: Vec<f64> = get(&summary, &format!("orientation.{which}.density")).as_array().expect("density").iter().map(|v| v.as_f64().expect("a density")).collect();
        assert_eq!(edges.len(), density.len() + 1, "{which}: one more edge than bins");
        assert!(density.iter().all(|&d| d >= 0.0 && d.is_finite()));
        let integral: f64 = density.iter().zip(edges.windows(2)).map(|(d, e)| d * (e[1] - e[0])).sum();
        assert!((integral - 1.0).abs() < 1e-9, "{which} orientation density integrates to {integral}");
    }

    // packing.json: the grains at t = 0 of the collapse.
    let packing = parse_json(&out.join("packing.json"));
    assert_eq!(get(&packing, "format").as_str(), Some("grainflow-packing"));
    assert_eq!(get(&packing, "version").as_u64(), Some(1));
    assert_eq!(get(&packing, "grains").as_array().expect("grains").len() as u64, n_grains);

    // VTK series.
    let vtk = out.join("vtk");
    for file in ["particles.pvd", "contacts.pvd", "walls.vtp"] {
        assert!(vtk.join(file).is_file(), "missing vtk/{file}; vtk/ has {:?}", list_files(&vtk));
    }
    let files = list_files(&vtk);
    let frames: Vec<&String> = files.iter().filter(|f| f.starts_with("particles_") && f.ends_with(".vtp")).collect();
    assert!(frames.len() >= 2, "expected at least two particle frames, found {frames:?}");
    for f in &frames {
        let digits = &f["particles_".len()..f.len() - ".vtp".len()];
        assert!(digits.len() == 6 && digits.bytes().all(|b| b.is_ascii_digit()), "frame file {f} is not particles_NNNNNN.vtp");
    }
    for series in ["particles", "contacts"] {
        let listed = pvd_files(&read(&vtk.join(format!("{series}.pvd"))));
        assert_eq!(listed.len(), frames.len(), "{series}.pvd lists {listed:?}");
        for f in &listed {
            assert!(vtk.join(f).is_file(), "{series}.pvd names {f}, which is missing");
        }
    }
}

#[test]
fn runs_are_deterministic() {
    let dir = TempDir::new("determinism");
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_tiny_column(&a);
    run_tiny_column(&b);
    assert_eq!(summary_without_wall_seconds(&a), summary_without_wall_seconds(&b), "summary.json differs beyond wall_seconds");
    assert_eq!(read(&a.join("packing.json")), read(&b.join("packing.json")), "packing.json differs");
    assert_eq!(read(&a.join("scene.toml")), read(&b.join("scene.toml")), "scene.toml differs");
    let files = list_files(&a.join("vtk"));
    assert_eq!(files, list_files(&b.join("vtk")), "the two runs wrote different VTK files");
    let mut compared = 0;
    for f in files.iter().filter(|f| f.ends_with(".vtp") || f.ends_with(".pvd")) {
        let (x, y) = (std::fs::read(a.join("vtk").join(f)).expect("readable"), std::fs::read(b.join("vtk").join(f)).expect("readable"));
        assert!(x == y, "vtk/{f} differs between two runs of the same scene");
        compared += 1;
    }
    assert!(compared >= 5, "compared only {compared} VTK files");
}

#[test]
fn packing_written_by_a_run_restarts_the_same_grains() {
    let dir = TempDir::new("packing_reuse");
    let out_a = dir.join("a");
    let a = run_tiny_column(&out_a);

    // Scene B: the same settings, grains from A's packing (absolute path).
    let packing = out_a.join("packing.json");
    let scene_b = dir.write("from_packing.toml", &tiny_packing_scene(packing.to_str().expect("a UTF-8 temp path")));
    let out_b = dir.join("b");
    granular_run(&scene_b, Some(&out_b), None).assert_success().assert_no_panic();
    let b = parse_json(&out_b.join("summary.json"));
    assert_eq!(get(&b, "n_grains"), get(&a, "n_grains"), "B does not start from A's grains");
    assert_eq!(get(&b, "n_disks"), get(&a, "n_disks"));
    assert_eq!(number(&b, "wall_seconds.preparation"), 0.0, "a packing read from a file takes no preparation");
    let r_star = number(&b, "R_star");
    assert!(r_star.is_finite(), "R_star = {r_star}");
    // The initial column is the same one: same height, and R_i (the right-most disk edge of the
    // packing) within the solver tolerance of A's column width.
    assert_eq!(number(&b, "initial_height"), number(&a, "initial_height"));
    assert!((number(&b, "R_i") - number(&a, "R_i")).abs() <= 1e-5, "R_i: A {} vs B {}", number(&a, "R_i"), number(&b, "R_i"));
    // B's packing.json (the grains it started from) holds A's grains, to rounding, and A's
    // force network exactly: B's first step starts from the forces A's column settled with.
    let (packing_a, packing_b) = (parse_json(&packing), parse_json(&out_b.join("packing.json")));
    assert_same_grains(&packing_a, &packing_b, 1e-12);
    assert!(!get(&packing_a, "contacts").as_array().expect("contacts").is_empty(), "A's packing has no contact forces");
    assert_eq!(get(&packing_a, "contacts"), get(&packing_b, "contacts"), "B does not start from A's contact forces");

    // The same packing named relative to the scene file.
    let scene_c = dir.write("relative.toml", &tiny_packing_scene("a/packing.json"));
    let out_c = dir.join("c");
    granular_run(&scene_c, Some(&out_c), None).assert_success().assert_no_panic();
    assert_eq!(summary_without_scene_name(&out_c), summary_without_scene_name(&out_b), "relative and absolute packing paths differ");
}

/// The same grains, in the same order, with positions and angles within `tol` (m, rad) and the
/// same disks.
fn assert_same_grains(a: &Value, b: &Value, tol: f64) {
    let (ga, gb) = (get(a, "grains").as_array().expect("grains"), get(b, "grains").as_array().expect("grains"));
    assert_eq!(ga.len(), gb.len(), "different numbers of grains");
    let numbers = |v: &Value| -> Vec<f64> {
        let mut out = Vec::new();
        fn walk(v: &Value, out: &mut Vec<f64>) {
            match v {
                Value::Number(n) => out.push(n.as_f64().expect("a number")),
                Value::Array(items) => items.iter().for_each(|x| walk(x, out)),
                Value::Object(map) => map.values().for_each(|x| walk(x, out)),
                _ => {}
            }
        }
        walk(v, &mut out);
        out
    };
    for (k, (x, y)) in ga.iter().zip(gb).enumerate() {
        let (nx, ny) = (numbers(x), numbers(y));
        assert_eq!(nx.len(), ny.len(), "grain {k} has a different shape:\n{x}\n{y}");
        for (u, v) in nx.iter().zip(&ny) {
            assert!((u - v).abs() <= tol, "grain {k} differs by more than {tol}:\n{x}\n{y}");
        }
    }
}

#[test]
fn packing_json_round_trips_exactly() {
    let dir = TempDir::new("packing_roundtrip");
    let out_a = dir.join("a");
    run_tiny_column(&out_a);
    let packing = out_a.join("packing.json");
    let scene_b = dir.write("from_packing.toml", &tiny_packing_scene(packing.to_str().expect("a UTF-8 temp path")));
    let out_b = dir.join("b");
    granular_run(&scene_b, Some(&out_b), None).assert_success();
    let (a, b) = (read(&packing), read(&out_b.join("packing.json")));
    let diffs: Vec<String> = a.lines().zip(b.lines()).filter(|(x, y)| x != y).map(|(x, y)| format!("  read {}\n  wrote {}", x.trim(), y.trim())).collect();
    assert!(a == b, "the packing read by B is written back changed ({} lines differ):\n{}", diffs.len(), diffs.join("\n"));
}

/// summary.json without wall_seconds and the scene name.
fn summary_without_scene_name(dir: &Path) -> Value {
    let mut summary = summary_without_wall_seconds(dir);
    summary.as_object_mut().expect("an object").remove("scene");
    summary
}

#[test]
fn default_output_folder_is_out_slash_scene_file_stem() {
    let dir = TempDir::new("default_out");
    let scene = dir.write("scenes/little.toml", &tiny_column_text());
    let work = dir.join("work");
    std::fs::create_dir_all(&work).expect("a working folder");
    granular_run(&scene, None, Some(&work)).assert_success().assert_no_panic();
    let out = work.join("out/little");
    for file in ["scene.toml", "summary.json", "packing.json", "vtk/particles.pvd"] {
        assert!(out.join(file).is_file(), "missing {}; the working folder has {:?}", out.join(file).display(), list_files(&work));
    }
    assert_eq!(list_files(&work), ["out"], "the run wrote outside out/");
    assert_eq!(list_files(&work.join("out")), ["little"]);
    assert_eq!(get(&parse_json(&out.join("summary.json")), "scene").as_str(), Some("little"));
}

#[test]
fn default_output_folder_uses_the_name_key() {
    let dir = TempDir::new("default_out_named");
    let scene = dir.write("scene.toml", &format!("name = \"named_run\"\n{}", tiny_column_text()));
    granular_run(&scene, None, Some(dir.path())).assert_success().assert_no_panic();
    assert!(dir.join("out/named_run/summary.json").is_file(), "no out/named_run/summary.json; out/ has {:?}", list_files(&dir.join("out")));
}

#[test]
fn resolved_scene_toml_reproduces_the_run() {
    let dir = TempDir::new("resolved_rerun");
    let first = dir.join("first");
    run_tiny_column(&first);
    // Rerun the written scene.toml (its name key keeps the scene name) from a copy.
    let copy = dir.write("resolved.toml", &read(&first.join("scene.toml")));
    let second = dir.join("second");
    granular_run(&copy, Some(&second), None).assert_success().assert_no_panic();
    assert_eq!(read(&second.join("scene.toml")), read(&first.join("scene.toml")), "scene.toml is not a fixed point");
    assert_eq!(summary_without_wall_seconds(&second), summary_without_wall_seconds(&first));
    assert_eq!(read(&second.join("packing.json")), read(&first.join("packing.json")));
}
