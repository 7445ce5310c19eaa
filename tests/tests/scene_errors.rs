//! Bad scene and packing files given to `granular run`: every one must end the process with a
//! non-zero exit code and a one-line `error: ...` on stderr that names the file, the key path and
//! what was expected, never with a panic.

use integration::{granular_run, replace_once, tiny_column_text, tiny_packing_scene, RunOutput, TempDir};
use std::path::{Path, PathBuf};

/// Writes `text` as `<label>.toml` in a fresh temporary folder and runs it with `--out` inside
/// that folder. Returns the folder (kept alive by the caller), the scene path and the output.
fn run_scene_text(label: &str, text: &str) -> (TempDir, PathBuf, RunOutput) {
    let dir = TempDir::new(label);
    let scene = dir.write(format!("{label}.toml"), text);
    let output = granular_run(&scene, Some(&dir.join("out")), None);
    (dir, scene, output)
}

/// The checks every bad input shares: non-zero exit, no panic, a message starting with
/// `error: ` that names `file`, and each of `needles`.
fn assert_error(output: &RunOutput, file: &Path, needles: &[&str]) {
    output.assert_failure();
    assert!(output.stderr.starts_with("error: "), "stderr does not start with `error: `:\n{}", output.stderr);
    output.assert_stderr_contains(&[&file.display().to_string()]);
    output.assert_stderr_contains(needles);
}

/// Scene errors: each `(label, scene text, needles)` is refused with a message naming the scene
/// file and each of `needles`.
fn assert_scene_errors<'a>(cases: impl IntoIterator<Item = (&'a str, String, &'a [&'a str])>) {
    for (label, text, needles) in cases {
        let (_dir, scene, output) = run_scene_text(label, &text);
        assert_error(&output, &scene, needles);
    }
}

// ---------------------------------------------------------------------------------------------
// Parse errors: unknown, missing and ill-typed keys.

#[test]
fn unknown_missing_and_malformed_keys_are_named() {
    let base = tiny_column_text();
    let materials = "[materials]\ngrain_density = 1840.0\ngrain_grain_friction = 0.5\ngrain_wall_friction = 0.3\n";
    assert_scene_errors([
        // An unknown key: its path and the allowed keys.
        ("unknown_key", replace_once(&base, "width = 0.02", "widht = 0.02"), &["key `column.widht`", "unknown field `widht`", "expected one of", "`width`"][..]),
        ("unknown_section", format!("{base}\n[colum]\nwidth = 0.02\n"), &["colum", "unknown field", "`column`"]),
        ("missing_key", replace_once(&base, "grain_density = 1840.0\n", ""), &["key `materials`", "missing field `grain_density`"]),
        ("missing_section", replace_once(&base, materials, ""), &["missing field `materials`"]),
        // Malformed TOML: the parser's message, with the file named.
        ("malformed_toml", replace_once(&base, "[box]", "[box"), &["invalid table header"]),
    ]);
}

#[test]
fn wrong_type_names_the_key_and_the_expected_type() {
    let text = replace_once(&tiny_column_text(), "grain_density = 1840.0", "grain_density = \"heavy\"");
    let (_dir, scene, output) = run_scene_text("wrong_type", &text);
    assert_error(&output, &scene, &["key `materials.grain_density`", "invalid type", "string", "expected"]);
    let stderr = output.stderr.to_lowercase();
    assert!(["f64", "float", "number"].iter().any(|t| stderr.contains(t)), "the message does not say a number was expected:\n{}", output.stderr);
}

#[test]
fn malformed_toml_reports_the_line() {
    let text = replace_once(&tiny_column_text(), "[box]", "[box");
    let line = text.lines().position(|l| l == "[box").expect("the broken header") + 1;
    let (_dir, scene, output) = run_scene_text("malformed_toml_line", &text);
    assert_error(&output, &scene, &[]);
    assert!(output.stderr.contains(&format!("line {line}")), "the message does not give line {line}:\n{}", output.stderr);
    assert_eq!(output.stderr.trim_end().lines().count(), 1, "the message is not one line:\n{}", output.stderr);
}

// ---------------------------------------------------------------------------------------------
// Range errors.

#[test]
fn out_of_range_values_are_rejected() {
    let base = tiny_column_text();
    let solver = |line: &str| format!("{base}\n[solver]\n{line}\n");
    let narrow = |width: &str, aspect_ratio: &str| replace_once(&replace_once(&base, "width = 0.02", width), "aspect_ratio = 1.0", aspect_ratio);
    let fractions = "grains = [{ disks = 3, fraction = 0.6 }, { disks = 2, fraction = 0.3 }]";
    assert_scene_errors([
        ("negative_density", replace_once(&base, "grain_density = 1840.0", "grain_density = -1840.0"), &["key `materials.grain_density`", "expected a finite value > 0", "found -1840"][..]),
        ("negative_friction", replace_once(&base, "grain_grain_friction = 0.5", "grain_grain_friction = -0.1"), &["key `materials.grain_grain_friction`", "expected a finite value >= 0", "found -0.1"]),
        ("negative_wall_friction", replace_once(&base, "grain_wall_friction = 0.3", "grain_wall_friction = -0.3"), &["key `materials.grain_wall_friction`", "expected a finite value >= 0", "found -0.3"]),
        ("zero_tolerance", solver("tolerance = 0.0"), &["key `solver.tolerance`", "expected a finite value > 0", "found 0"]),
        ("negative_tolerance", solver("tolerance = -1e-6"), &["key `solver.tolerance`", "expected a finite value > 0", "found -0.000001"]),
        // normal_residual outside the unit interval.
        ("normal_residual", solver("normal_residual = 0.0"), &["key `solver.normal_residual`", "expected a fraction of the velocity tolerance in (0, 1]"]),
        ("normal_residual", solver("normal_residual = 1.5"), &["key `solver.normal_residual`", "expected a fraction of the velocity tolerance in (0, 1]"]),
        ("relative_residual", solver("relative_residual = -0.01"), &["key `solver.relative_residual`", "expected a finite value >= 0", "found -0.01"]),
        ("fractions", replace_once(&base, "grains = [{ disks = 3, fraction = 1.0 }]", fractions), &["key `column.grains`", "expected fractions summing to 1", "found 0.8999"]),
        // A·R_i = 3 × 0.02 = 0.06 m > box.height = 0.05 m.
        ("column_too_tall", replace_once(&base, "aspect_ratio = 1.0", "aspect_ratio = 3.0"), &["key `column.aspect_ratio`", "box height 0.05 m", "found 3"]),
        // R_i = box.width = 0.1 m (the column must be strictly narrower); A·R_i = 0.05 m fits.
        ("column_too_wide", narrow("width = 0.1", "aspect_ratio = 0.5"), &["key `column.width`", "narrower than the box", "box.width = 0.1 m", "found 0.1"]),
        ("column_wider", narrow("width = 0.2", "aspect_ratio = 0.2"), &["key `column.width`", "narrower than the box", "found 0.2"]),
        // The grains come from exactly one of [column] and [packing].
        ("neither", integration::tiny_scene_without_column(), &["key `column`", "a [column] section or a [packing] section", "found neither"]),
        ("both", format!("{base}\n[packing]\nfile = \"packing.json\"\n"), &["key `column`", "either a [column] or a [packing] section, not both", "found both"]),
    ]);
}

#[test]
fn missing_scene_file_is_reported() {
    let dir = TempDir::new("missing_scene");
    let scene = dir.join("no_such_scene.toml");
    let output = granular_run(&scene, Some(&dir.join("out")), None);
    assert_error(&output, &scene, &["cannot read the scene file"]);
    assert!(!dir.join("out").exists(), "a failed load must not create the output folder");
}

// ---------------------------------------------------------------------------------------------
// Packing files.

/// Radius of the packing disks (half of 2.15 mm).
const R: f64 = 1.075e-3;

/// A horizontal grain of three touching disks centred at (x, y), as packing JSON.
fn grain(x: f64, y: f64) -> String {
    let d = 2.0 * R;
    format!(
        r#"{{"position": [{x}, {y}], "angle": 0.0, "disks": [{{"offset": [{}, 0.0], "radius": {R}}}, {{"offset": [0.0, 0.0], "radius": {R}}}, {{"offset": [{d}, 0.0], "radius": {R}}}]}}"#,
        -d
    )
}

fn packing(format: &str, version: u32, grains: &[String]) -> String {
    format!("{{\"format\": \"{format}\", \"version\": {version}, \"grains\": [\n{}\n]}}\n", grains.join(",\n"))
}

/// Writes `packing.json` (contents `json`) and a tiny scene reading it, runs the scene, and
/// checks the error names the packing file and each of `needles`.
fn assert_packing_error(label: &str, json: &str, needles: &[&str]) -> RunOutput {
    let dir = TempDir::new(label);
    let file = dir.write("packing.json", json);
    let scene = dir.write(format!("{label}.toml"), &tiny_packing_scene("packing.json"));
    let output = granular_run(&scene, Some(&dir.join("out")), None);
    assert_error(&output, &file, needles);
    output
}

#[test]
fn valid_hand_written_packing_runs() {
    // The control case of the packing error tests: the same two grains, apart, are accepted.
    let dir = TempDir::new("valid_packing");
    dir.write("packing.json", &packing("grainflow-packing", 1, &[grain(0.004, R), grain(0.012, R)]));
    let scene = dir.write("valid_packing.toml", &tiny_packing_scene("packing.json"));
    granular_run(&scene, Some(&dir.join("out")), None).assert_success().assert_no_panic();
    assert!(dir.join("out/summary.json").is_file());
}

/// Two grains apart (0 and 1) and the one contact `contact` (JSON), as packing JSON.
fn packing_with_contact(contact: &str) -> String {
    let json = packing("grainflow-packing", 1, &[grain(0.004, R), grain(0.012, R)]);
    json.trim_end().strip_suffix('}').expect("a JSON object").to_string() + &format!(", \"contacts\": [{contact}]}}")
}

#[test]
fn bad_packings_are_named_with_the_grain_or_key() {
    let valid = |grains: &[String]| packing("grainflow-packing", 1, grains);
    let one = valid(&[grain(0.004, R)]);
    let cases = [
        // Grains 1 and 2 sit at the same place; grain 0 is clear of both.
        ("overlap", valid(&[grain(0.004, R), grain(0.012, R), grain(0.012, R)]), &["grains 1 and 2", "overlap", "solver.tolerance"][..]),
        // Grain 1 lies beyond the right wall at x = box.width = 0.1 m.
        ("outside", valid(&[grain(0.004, R), grain(0.2, R)]), &["grain 1", "outside the box"]),
        ("below_floor", valid(&[grain(0.004, R), grain(0.012, 0.0)]), &["grain 1", "outside the box"]),
        // Malformed JSON is reported with its location.
        ("malformed_json", one[..one.len() - 4].to_string(), &["key `grains`", "line "]),
        ("wrong_format", packing("some-other-format", 1, &[grain(0.004, R)]), &["expected format \"grainflow-packing\" version 1", "found \"some-other-format\""]),
        ("wrong_version", packing("grainflow-packing", 2, &[grain(0.004, R)]), &["expected format \"grainflow-packing\" version 1", "version 2"]),
        ("no_grains", valid(&[]), &["key `grains`", "at least one grain"]),
        ("contact_grain", packing_with_contact(r#"{"grain": 5, "disk": 0, "other": {"wall": 0}, "normal_force": 1.0, "tangential_force": 0.0}"#), &["contacts[0]", "grain 5"]),
        ("contact_force", packing_with_contact(r#"{"grain": 0, "disk": 0, "other": {"wall": 0}, "normal_force": -1.0, "tangential_force": 0.0}"#), &["contacts[0]", "normal_force ≥ 0", "-1"]),
    ];
    for (label, json, needles) in cases {
        assert_packing_error(label, &json, needles);
    }
}

#[test]
fn missing_packing_file_is_reported() {
    let dir = TempDir::new("missing_packing");
    let scene = dir.write("missing_packing.toml", &tiny_packing_scene("no_such_packing.json"));
    let output = granular_run(&scene, Some(&dir.join("out")), None);
    assert_error(&output, &dir.join("no_such_packing.json"), &["cannot read the packing"]);
}
