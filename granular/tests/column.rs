//! Column preparation: no overlaps, a settled area fraction in the range of 2D packings of rods,
//! the drawn orientation distribution kept by the frozen-rotation fall, and determinism.

use granular::output::packing::Packing;
use granular::scene::{build_world, LoadedScene};

fn scene(mean: f64, std: f64, seed: u64) -> LoadedScene {
    let text = format!(
        r#"
[materials]
grain_density = 1840.0
grain_grain_friction = 0.9
grain_wall_friction = 0.3
[box]
width = 0.2
height = 0.1
[column]
width = 0.04
aspect_ratio = 1.0
disk_diameter = 2.15e-3
polydispersity = 0.1
grains = [{{ disks = 3, fraction = 0.79 }}, {{ disks = 4, fraction = 0.21 }}]
seed = {seed}
orientation = {{ mean = {mean}, std = {std} }}
"#
    );
    LoadedScene::from_text(&text, "column-test").unwrap()
}

#[test]
fn prepared_column_is_dense_without_overlap_and_keeps_its_orientations() {
    let loaded = scene(0.3, 0.1, 5);
    let prepared = build_world(&loaded, &mut |_, _| {}).unwrap();
    let w = &prepared.world;
    assert!(prepared.stages.iter().all(|s| s.at_rest), "{:?}", prepared.stages);
    // Interpenetration below the geometric tolerance (1e-6 m) everywhere.
    let tol = loaded.scene.solver.tolerance;
    let packing = Packing::from_world(w);
    let disks: Vec<_> = packing.grains.iter().enumerate().flat_map(|(g, grain)| grain.world_disks().map(move |(x, r)| (g, x, r)).collect::<Vec<_>>()).collect();
    for (a, &(ga, xa, ra)) in disks.iter().enumerate() {
        assert!(xa.y - ra >= -tol && xa.x - ra >= -tol && xa.x + ra <= 0.04 + tol, "disk outside the column");
        for &(gb, xb, rb) in &disks[a + 1..] {
            assert!(ga == gb || (xa - xb).norm() - ra - rb >= -tol, "grains {ga} and {gb} overlap");
        }
    }
    // Settled 2D columns of such rods reach an area fraction of about 0.66–0.70 (DESIGN.md §6);
    // a narrow column (wall effects over 20 grain widths) is allowed 0.60–0.75.
    let height = disks.iter().map(|d| d.1.y + d.2).fold(0.0, f64::max);
    let area: f64 = disks.iter().map(|d| std::f64::consts::PI * d.2 * d.2).sum();
    let fraction = area / (0.04 * height);
    assert!((0.60..=0.75).contains(&fraction), "area fraction {fraction}");
    // Trimmed to the target height A R_i = 0.04 m within one grain length (≈ 8.6 mm).
    assert!((height - 0.04).abs() < 8.6e-3, "height {height}");
    // Frozen rotations during the fall keep the drawn N(0.3, 0.1) rad: after the release and the
    // final settling the mean stays within 0.1 rad (the grains tilt a little as they lock).
    let n = packing.grains.len() as f64;
    let mean = packing.grains.iter().map(|g| granular::measure::fold_orientation(g.angle)).sum::<f64>() / n;
    assert!((mean - 0.3).abs() < 0.1, "mean orientation {mean}");
}

#[test]
fn preparation_is_deterministic() {
    let a = build_world(&scene(0.0, 10.0, 9), &mut |_, _| {}).unwrap();
    let b = build_world(&scene(0.0, 10.0, 9), &mut |_, _| {}).unwrap();
    let (pa, pb) = (Packing::from_world(&a.world), Packing::from_world(&b.world));
    assert_eq!(serde_json::to_string(&pa).unwrap(), serde_json::to_string(&pb).unwrap());
}
