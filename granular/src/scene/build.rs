//! From a scene to a world ready for the collapse: walls, gate and grains.

use super::{LoadedScene, Scene, SceneError};
use crate::geometry::{disk_disk, Vec2};
use crate::output::packing::{PackedGrain, Packing};
use crate::pipeline::{FrictionTable, World, WorldSettings};
use std::path::Path;

/// Material ids in the friction table.
pub const GRAIN: u8 = 0;
pub const WALL: u8 = 1;

/// A world at t = 0 of the collapse, still closed by its gate.
pub struct Prepared {
    pub world: World,
    /// Segment index of the gate.
    pub gate: usize,
    /// Initial column width R_i (m).
    pub r_i: f64,
    /// Wall seconds spent preparing the column (0 for a packing read from a file), and its stages.
    pub preparation_seconds: f64,
    pub stages: Vec<super::PreparationStage>,
}

/// World settings and friction table of a scene: its `[solver]` section as it is, with the
/// alert distance resolved (`max_radius` by default) and the sub-step rule of `[time]`.
pub fn world_settings(scene: &Scene, max_radius: f64) -> (WorldSettings, FrictionTable) {
    let s = scene.solver;
    let settings = WorldSettings {
        solver: s,
        alert_distance: s.alert_distance.unwrap_or(max_radius),
        max_halvings: s.max_halvings,
        max_displacement_fraction: scene.time.max_displacement,
        min_substeps: scene.time.min_substeps,
    };
    let mut friction = FrictionTable::new(2);
    friction.set(GRAIN, GRAIN, scene.materials.grain_grain_friction);
    friction.set(GRAIN, WALL, scene.materials.grain_wall_friction);
    (settings, friction)
}

/// A world with the box (floor, left and right walls of height `wall_height`), a gate at
/// x = `gate_x` (segments 0 to 3, [`crate::output::packing::WALLS`]) and the grains of `packing`,
/// warm-started with its contact forces. Returns the world and the gate's segment.
pub fn world_from_packing(scene: &Scene, packing: &Packing, gate_x: f64, wall_height: f64) -> (World, usize) {
    let max_radius = packing.grains.iter().flat_map(|g| g.disks.iter().map(|d| d.radius)).fold(0.0, f64::max);
    let (settings, friction) = world_settings(scene, max_radius);
    let mut world = World::empty(friction, Vec2::from(scene.gravity), settings);
    let (w, h) = (scene.domain.width, wall_height);
    world.add_wall(Vec2::new(0.0, 0.0), Vec2::new(w, 0.0), WALL);
    world.add_wall(Vec2::new(0.0, 0.0), Vec2::new(0.0, h), WALL);
    world.add_wall(Vec2::new(w, 0.0), Vec2::new(w, h), WALL);
    let gate = world.add_wall(Vec2::new(gate_x, 0.0), Vec2::new(gate_x, h), WALL);
    for g in &packing.grains {
        let disks: Vec<(Vec2, f64)> = g.disks.iter().map(|d| (Vec2::from(d.offset), d.radius)).collect();
        let k = world.add_grain(Vec2::from(g.position), g.angle, &disks, scene.materials.grain_density, GRAIN);
        world.bodies.velocity[k] = Vec2::from(g.velocity);
        world.bodies.omega[k] = g.angular_velocity;
    }
    // The list is stale (grains were added): its first rebuild keeps these forces for the pairs
    // it finds. From zero instead, a column at rest must rebuild the network that holds its
    // weight through every layer, at many times the cost of a later step.
    world.broad.candidates = packing.candidates();
    (world, gate)
}

/// Builds the t = 0 world of a scene: prepares its column (reporting through `progress`), or
/// reads its packing file and checks that the grains fit the box without overlapping.
pub fn build_world(loaded: &LoadedScene, progress: &mut dyn FnMut(&str, &World)) -> Result<Prepared, SceneError> {
    let scene = &loaded.scene;
    let scene_path = loaded.source.clone().unwrap_or_else(|| loaded.name().into());
    if let Some(column) = &scene.column {
        let start = std::time::Instant::now();
        let (packing, stages) = super::prepare_column(scene, column, &scene_path, progress)?;
        let (world, gate) = world_from_packing(scene, &packing, column.width, scene.domain.height);
        return Ok(Prepared { world, gate, r_i: column.width, preparation_seconds: start.elapsed().as_secs_f64(), stages });
    }
    let source = scene.packing.as_ref().expect("validated: a scene has a column or a packing");
    let file = loaded.resolve(&source.file);
    let packing = Packing::read(&file).map_err(|message| SceneError::Packing { path: file.clone(), message })?;
    check_packing(&packing, scene, &file)?;
    let right_edge = packing.grains.iter().flat_map(|g| g.world_disks().map(|(x, r)| x.x + r).collect::<Vec<_>>()).fold(0.0, f64::max);
    let r_i = source.width.unwrap_or(right_edge);
    let (world, gate) = world_from_packing(scene, &packing, right_edge, scene.domain.height);
    Ok(Prepared { world, gate, r_i, preparation_seconds: 0.0, stages: Vec::new() })
}

/// Every disk inside the box, and no two grains overlapping by more than the solver tolerance.
fn check_packing(packing: &Packing, scene: &Scene, file: &Path) -> Result<(), SceneError> {
    let disks: Vec<(usize, Vec2, f64)> = packing.grains.iter().enumerate().flat_map(|(g, grain): (usize, &PackedGrain)| grain.world_disks().map(move |(x, r)| (g, x, r))).collect();
    let tol = scene.solver.tolerance;
    for &(g, x, r) in &disks {
        if x.x - r < -tol || x.x + r > scene.domain.width + tol || x.y - r < -tol || x.y + r > scene.domain.height + tol {
            return Err(SceneError::Packing {
                path: file.to_path_buf(),
                message: format!("grain {g}: a disk at ({:.6}, {:.6}) m of radius {r} m lies outside the box [0, {}] × [0, {}] m", x.x, x.y, scene.domain.width, scene.domain.height),
            });
        }
    }
    let mut order: Vec<usize> = (0..disks.len()).collect();
    order.sort_by(|&a, &b| disks[a].1.x.total_cmp(&disks[b].1.x));
    let r_max = disks.iter().map(|d| d.2).fold(0.0, f64::max);
    for (n, &i) in order.iter().enumerate() {
        for &j in &order[n + 1..] {
            if disks[j].1.x - disks[i].1.x > 2.0 * r_max {
                break;
            }
            let (gi, xi, ri) = disks[i];
            let (gj, xj, rj) = disks[j];
            let gap = disk_disk(xi, ri, xj, rj).gap;
            if gi != gj && gap < -tol {
                return Err(SceneError::Packing {
                    path: file.to_path_buf(),
                    message: format!("grains {} and {} overlap by {:.3e} m (more than solver.tolerance = {tol} m)", gi.min(gj), gi.max(gj), -gap),
                });
            }
        }
    }
    Ok(())
}
