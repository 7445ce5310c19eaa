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

/// Area fraction of the column's bulk, sampled on a 200 × 200 grid (standard error ≈ 0.002): the
/// band between one grain length (8.6 mm) from the floor, the walls and the free surface, so
/// that neither the ordering against flat walls nor the rough surface counts.
fn bulk_area_fraction(disks: &[(usize, granular::geometry::Vec2, f64)], height: f64) -> f64 {
    let margin = 8.6e-3;
    let (x0, x1, y0, y1) = (margin, 0.04 - margin, margin, height - margin);
    let n = 200;
    let mut inside = 0usize;
    for i in 0..n {
        for j in 0..n {
            let p = granular::geometry::Vec2::new(x0 + (i as f64 + 0.5) / n as f64 * (x1 - x0), y0 + (j as f64 + 0.5) / n as f64 * (y1 - y0));
            if disks.iter().any(|&(_, c, r)| (p - c).norm_squared() <= r * r) {
                inside += 1;
            }
        }
    }
    inside as f64 / (n * n) as f64
}

/// Over 20 seeds the near-aligned N(0.3, 0.1) column always prepares (random sequential addition
/// used to give up for 5 of them), and its bulk area fraction is that of settled rods. Measured:
/// bulk 0.647 ± 0.021 (standard error of the mean 0.005; 0.647 ± 0.026 when every preparation
/// stage started from zero contact forces), whole column 0.603 ± 0.014 (its top
/// disk sets the height, so the rough surface counts). Settled columns of such grains reach
/// 0.66–0.70 (docs/design.md §7) over their bulk; this column is only five grain lengths wide and
/// its bulk window lies within a grain length of the walls, which loosen the packing, so the
/// mean is asserted within 0.62–0.72 (0.04 below and 0.02 above the study's range, 7 and 3
/// standard errors from the measured mean).
#[test]
fn columns_of_20_seeds_prepare_and_their_bulk_area_fraction_is_that_of_settled_rods() {
    let mut bulk = Vec::new();
    for seed in 1..=20 {
        let prepared = build_world(&scene(0.3, 0.1, seed), &mut |_, _| {}).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let disks = world_disks(&Packing::from_world(&prepared.world));
        let height = disks.iter().map(|d| d.1.y + d.2).fold(0.0, f64::max);
        bulk.push(bulk_area_fraction(&disks, height));
    }
    let mean = bulk.iter().sum::<f64>() / bulk.len() as f64;
    let std = (bulk.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (bulk.len() - 1) as f64).sqrt();
    eprintln!("bulk area fraction over {} seeds: {mean:.4} ± {std:.4}", bulk.len());
    assert!((0.62..=0.72).contains(&mean), "mean bulk area fraction {mean}");
}

/// Every disk of a packing in world coordinates, with its grain: (grain, centre, radius).
fn world_disks(packing: &Packing) -> Vec<(usize, granular::geometry::Vec2, f64)> {
    packing.grains.iter().enumerate().flat_map(|(g, grain)| grain.world_disks().map(move |(x, r)| (g, x, r)).collect::<Vec<_>>()).collect()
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
    let disks = world_disks(&packing);
    for (a, &(ga, xa, ra)) in disks.iter().enumerate() {
        assert!(xa.y - ra >= -tol && xa.x - ra >= -tol && xa.x + ra <= 0.04 + tol, "disk outside the column");
        for &(gb, xb, rb) in &disks[a + 1..] {
            assert!(ga == gb || (xa - xb).norm() - ra - rb >= -tol, "grains {ga} and {gb} overlap");
        }
    }
    // The bulk area fraction of this seed within 3 standard deviations of the 20-seed mean
    // (0.647 ± 0.026 before the stages carried their contact forces, see the seed test below).
    let height = disks.iter().map(|d| d.1.y + d.2).fold(0.0, f64::max);
    let fraction = bulk_area_fraction(&disks, height);
    assert!((0.569..=0.725).contains(&fraction), "bulk area fraction {fraction}");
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

/// The prepared world starts from the contact forces its column settled with, not from zero. Its
/// first step then costs what the steps of the settled column cost (the closed column at rest,
/// KE/m about 1e-8 J/kg: measured 1.07 local solves per contact, then at most 1.08 over the next
/// three steps), where from zero the Gauss–Seidel solve rebuilds the whole force network through
/// every layer of the column (measured 948 local solves per contact, its sub-step halved for lack
/// of convergence). Asserted: the first step within 1.5 times the dearest of the next three (a
/// warm start that is the settled network, not an exact copy of a later step's), and from zero
/// more than 100 times that (a tenth of the measured ratio).
#[test]
fn a_prepared_column_starts_from_its_settled_contact_forces() {
    let loaded = scene(0.3, 0.1, 5);
    let prepared = build_world(&loaded, &mut |_, _| {}).unwrap();
    let dt = loaded.scene.time.dt;
    let step = |world: &mut granular::pipeline::World| {
        let before = world.stats.local_solves;
        world.advance(dt);
        (world.stats.local_solves - before) as f64 / world.contacts.len() as f64
    };
    let mut world = prepared.world.clone();
    let first = step(&mut world);
    let settled = (0..3).map(|_| step(&mut world)).fold(0.0, f64::max);
    let mut cold = prepared.world.clone();
    cold.broad.candidates.clear();
    let from_zero = step(&mut cold);
    eprintln!("local solves per contact: first step {first:.2}, next three at most {settled:.2}, first from zero {from_zero:.2}");
    assert!(first <= 1.5 * settled, "first step {first} against {settled}");
    assert!(from_zero > 100.0 * settled, "from zero {from_zero} against {settled}");
}
