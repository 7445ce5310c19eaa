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

/// A scene error: the message names the scene file and each of `needles`.
fn assert_scene_error(label: &str, text: &str, needles: &[&str]) {
    let (_dir, scene, output) = run_scene_text(label, text);
    assert_error(&output, &scene, needles);
}

// ---------------------------------------------------------------------------------------------
// Parse errors: unknown, missing and ill-typed keys.

#[test]
fn unknown_key_is_named_with_its_path_and_the_allowed_keys() {
    let text = replace_once(&tiny_column_text(), "width = 0.02", "widht = 0.02");
    assert_scene_error("unknown_key", &text, &["key `column.widht`", "unknown field `widht`", "expected one of", "`width`"]);
}

#[test]
fn unknown_top_level_section_is_rejected() {
    let text = format!("{}\n[colum]\nwidth = 0.02\n", tiny_column_text());
    assert_scene_error("unknown_section", &text, &["colum", "unknown field", "`column`"]);
}

#[test]
fn missing_required_key_is_named() {
    let text = replace_once(&tiny_column_text(), "grain_density = 1840.0\n", "");
    assert_scene_error("missing_key", &text, &["key `materials`", "missing field `grain_density`"]);
}

#[test]
fn missing_required_section_is_named() {
    let text = replace_once(
        &tiny_column_text(),
        "[materials]\ngrain_density = 1840.0\ngrain_grain_friction = 0.5\ngrain_wall_friction = 0.3\n",
        "",
    );
    assert_scene_error("missing_section", &text, &["missing field `materials`"]);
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
fn malformed_toml_names_the_file() {
    let text = replace_once(&tiny_column_text(), "[box]", "[box");
    let (_dir, scene, output) = run_scene_text("malformed_toml", &text);
    assert_error(&output, &scene, &["invalid table header"]);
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
fn negative_density_is_rejected() {
    let text = replace_once(&tiny_column_text(), "grain_density = 1840.0", "grain_density = -1840.0");
    assert_scene_error("negative_density", &text, &["key `materials.grain_density`", "expected a finite value > 0", "found -1840"]);
}

#[test]
fn negative_grain_friction_is_rejected() {
    let text = replace_once(&tiny_column_text(), "grain_grain_friction = 0.5", "grain_grain_friction = -0.1");
    assert_scene_error("negative_friction", &text, &["key `materials.grain_grain_friction`", "expected a finite value >= 0", "found -0.1"]);
}

#[test]
fn negative_wall_friction_is_rejected() {
    let text = replace_once(&tiny_column_text(), "grain_wall_friction = 0.3", "grain_wall_friction = -0.3");
    assert_scene_error("negative_wall_friction", &text, &["key `materials.grain_wall_friction`", "expected a finite value >= 0", "found -0.3"]);
}

#[test]
fn zero_tolerance_is_rejected() {
    let text = format!("{}\n[solver]\ntolerance = 0.0\n", tiny_column_text());
    assert_scene_error("zero_tolerance", &text, &["key `solver.tolerance`", "expected a finite value > 0", "found 0"]);
}

#[test]
fn negative_tolerance_is_rejected() {
    let text = format!("{}\n[solver]\ntolerance = -1e-6\n", tiny_column_text());
    assert_scene_error("negative_tolerance", &text, &["key `solver.tolerance`", "expected a finite value > 0", "found -0.000001"]);
}

#[test]
fn normal_residual_outside_the_unit_interval_is_rejected() {
    for value in ["0.0", "1.5"] {
        let text = format!("{}\n[solver]\nnormal_residual = {value}\n", tiny_column_text());
        assert_scene_error("normal_residual", &text, &["key `solver.normal_residual`", "expected a fraction of the velocity tolerance in (0, 1]"]);
    }
}

#[test]
fn negative_relative_residual_is_rejected() {
    let text = format!("{}\n[solver]\nrelative_residual = -0.01\n", tiny_column_text());
    assert_scene_error("relative_residual", &text, &["key `solver.relative_residual`", "expected a finite value >= 0", "found -0.01"]);
}

#[test]
fn fractions_not_summing_to_one_are_rejected() {
    let text = replace_once(
        &tiny_column_text(),
        "grains = [{ disks = 3, fraction = 1.0 }]",
        "grains = [{ disks = 3, fraction = 0.6 }, { disks = 2, fraction = 0.3 }]",
    );
    assert_scene_error("fractions", &text, &["key `column.grains`", "expected fractions summing to 1", "found 0.8999"]);
}

#[test]
fn column_taller_than_the_box_is_rejected() {
    // A·R_i = 3 × 0.02 = 0.06 m > box.height = 0.05 m.
    let text = replace_once(&tiny_column_text(), "aspect_ratio = 1.0", "aspect_ratio = 3.0");
    assert_scene_error("column_too_tall", &text, &["key `column.aspect_ratio`", "box height 0.05 m", "found 3"]);
}

#[test]
fn column_as_wide_as_the_box_is_rejected() {
    // R_i = box.width = 0.1 m (the column must be strictly narrower); A·R_i = 0.05 m fits.
    let text = replace_once(&tiny_column_text(), "width = 0.02", "width = 0.1");
    let text = replace_once(&text, "aspect_ratio = 1.0", "aspect_ratio = 0.5");
    assert_scene_error("column_too_wide", &text, &["key `column.width`", "narrower than the box", "box.width = 0.1 m", "found 0.1"]);
}

#[test]
fn column_wider_than_the_box_is_rejected() {
    let text = replace_once(&tiny_column_text(), "width = 0.02", "width = 0.2");
    let text = replace_once(&text, "aspect_ratio = 1.0", "aspect_ratio = 0.2");
    assert_scene_error("column_wider", &text, &["key `column.width`", "narrower than the box", "found 0.2"]);
}

#[test]
fn neither_column_nor_packing_is_rejected() {
    let text = integration::tiny_scene_without_column();
    assert_scene_error("neither", &text, &["key `column`", "a [column] section or a [packing] section", "found neither"]);
}

#[test]
fn both_column_and_packing_are_rejected() {
    let text = format!("{}\n[packing]\nfile = \"packing.json\"\n", tiny_column_text());
    assert_scene_error("both", &text, &["key `column`", "either a [column] or a [packing] section, not both", "found both"]);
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

#[test]
fn overlapping_grains_are_named_by_index() {
    // Grains 1 and 2 sit at the same place; grain 0 is clear of both.
    let json = packing("grainflow-packing", 1, &[grain(0.004, R), grain(0.012, R), grain(0.012, R)]);
    assert_packing_error("overlap", &json, &["grains 1 and 2", "overlap", "solver.tolerance"]);
}

#[test]
fn grain_outside_the_box_is_named() {
    // Grain 1 lies beyond the right wall at x = box.width = 0.1 m.
    let json = packing("grainflow-packing", 1, &[grain(0.004, R), grain(0.2, R)]);
    assert_packing_error("outside", &json, &["grain 1", "outside the box"]);
}

#[test]
fn grain_below_the_floor_is_named() {
    let json = packing("grainflow-packing", 1, &[grain(0.004, R), grain(0.012, 0.0)]);
    assert_packing_error("below_floor", &json, &["grain 1", "outside the box"]);
}

#[test]
fn malformed_packing_json_is_reported_with_its_location() {
    let json = packing("grainflow-packing", 1, &[grain(0.004, R)]);
    let truncated = &json[..json.len() - 4];
    assert_packing_error("malformed_json", truncated, &["key `grains`", "line "]);
}

#[test]
fn wrong_packing_format_tag_is_rejected() {
    let json = packing("some-other-format", 1, &[grain(0.004, R)]);
    assert_packing_error("wrong_format", &json, &["expected format \"grainflow-packing\" version 1", "found \"some-other-format\""]);
}

#[test]
fn wrong_packing_version_is_rejected() {
    let json = packing("grainflow-packing", 2, &[grain(0.004, R)]);
    assert_packing_error("wrong_version", &json, &["expected format \"grainflow-packing\" version 1", "version 2"]);
}

#[test]
fn packing_with_no_grains_is_rejected() {
    let json = packing("grainflow-packing", 1, &[]);
    assert_packing_error("no_grains", &json, &["key `grains`", "at least one grain"]);
}

/// Two grains apart (0 and 1) and the one contact `contact` (JSON), as packing JSON.
fn packing_with_contact(contact: &str) -> String {
    let json = packing("grainflow-packing", 1, &[grain(0.004, R), grain(0.012, R)]);
    json.trim_end().strip_suffix('}').expect("a JSON object").to_string() + &format!(", \"contacts\": [{contact}]}}")
}

#[test]
fn packing_contact_with_a_missing_grain_is_named() {
    let json = packing_with_contact(r#"{"grain": 5, "disk": 0, "other": {"wall": 0}, "normal_force": 1.0, "tangential_force": 0.0}"#);
    assert_packing_error("contact_grain", &json, &["contacts[0]", "grain 5"]);
}

#[test]
fn packing_contact_with_a_negative_normal_force_is_named() {
    let json = packing_with_contact(r#"{"grain": 0, "disk": 0, "other": {"wall": 0}, "normal_force": -1.0, "tangential_force": 0.0}"#);
    assert_packing_error("contact_force", &json, &["contacts[0]", "normal_force ≥ 0", "-1"]);
}

#[test]
fn missing_packing_file_is_reported() {
    let dir = TempDir::new("missing_packing");
    let scene = dir.write("missing_packing.toml", &tiny_packing_scene("no_such_packing.json"));
    let output = granular_run(&scene, Some(&dir.join("out")), None);
    assert_error(&output, &dir.join("no_such_packing.json"), &["cannot read the packing"]);
}
