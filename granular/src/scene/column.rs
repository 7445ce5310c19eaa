//! Column preparation (docs/design.md §7): random sequential addition of grains at their drawn
//! orientations in a loose packing behind the gate, a fall under gravity (rotations optionally
//! frozen), release of the rotations, trimming above the target height, and a final settling.

use super::build::world_from_packing;
use super::{Column, Scene, SceneError};
use crate::geometry::{collinear_clump, rotate, Vec2};
use crate::measure::fold_orientation;
use crate::output::packing::{PackedDisk, PackedGrain, Packing, FORMAT, VERSION};
use crate::pipeline::{RestCriterion, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::f64::consts::PI;
use std::path::Path;

/// Attempts to place one grain before random sequential addition gives up.
const RSA_ATTEMPTS: usize = 20_000;

/// One settling stage of a column preparation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PreparationStage {
    pub stage: String,
    /// Simulated time (s), sub-steps, and whether the stage ended at rest (else out of time).
    pub simulated_time: f64,
    pub sub_steps: u64,
    pub at_rest: bool,
    pub grains: usize,
}

/// Prepares the settled column of `column` (deterministic for a given seed) and returns it as a
/// packing at rest (velocities set to zero) with the contact forces it settled with, grains
/// ordered bottom to top, and its stages.
pub fn prepare_column(scene: &Scene, column: &Column, path: &Path, progress: &mut dyn FnMut(&str, &World)) -> Result<(Packing, Vec<PreparationStage>), SceneError> {
    let mut rng = ChaCha8Rng::seed_from_u64(column.seed);
    let height = column.aspect_ratio * column.width;
    let (grains, top) = random_sequential_addition(column, height, &mut rng, path)?;
    let walls = top.max(scene.domain.height);
    let mut packing = Packing { format: FORMAT.into(), version: VERSION, grains, contacts: Vec::new() };
    let criterion = RestCriterion {
        dt: column.preparation.dt,
        rest_energy: scene.time.rest_energy,
        min_duration: scene.time.min_time,
        max_duration: column.preparation.max_settle_time,
    };
    let mut stages = Vec::new();
    let mut settle = |packing: &Packing, stage: &str, frozen: bool, rest_energy: f64| -> Packing {
        let (mut world, _) = world_from_packing(scene, packing, column.width, walls);
        world.bodies.set_rotation_frozen(frozen);
        let at_rest = world
            .advance_until_rest(&RestCriterion { rest_energy, ..criterion }, |w| -> Result<(), std::convert::Infallible> {
                progress(stage, w);
                Ok(())
            })
            .unwrap_or_else(|never| match never {});
        world.bodies.set_rotation_frozen(false);
        stages.push(PreparationStage { stage: stage.into(), simulated_time: world.time, sub_steps: world.stats.sub_steps, at_rest, grains: packing.grains.len() });
        Packing::from_world(&world)
    };
    // Each stage starts from the contact forces the previous one ended with (they travel in the
    // packing), so that only the first builds its force network from zero.
    let rest = scene.time.rest_energy;
    packing = settle(&packing, "fall", column.preparation.freeze_rotations, column.preparation.fall_energy.max(rest));
    packing = settle(&packing, "release", false, rest);
    let kept: Vec<usize> = (0..packing.grains.len()).filter(|&g| packing.grains[g].position[1] <= height).collect();
    packing = settle(&packing.reorder(&kept), "settle", false, rest);
    let mut order: Vec<usize> = (0..packing.grains.len()).collect();
    order.sort_by(|&a, &b| packing.grains[a].position[1].total_cmp(&packing.grains[b].position[1]));
    packing = packing.reorder(&order);
    for g in &mut packing.grains {
        g.velocity = [0.0, 0.0];
        g.angular_velocity = 0.0;
    }
    Ok((packing, stages))
}

/// Number of grains to drop so that the settled column overfills the height `height` at the
/// area fraction `fill_fraction`: N = ⌈φ_fill R_i H / ā⌉, ā the mean grain area
/// Σ f_n n π E[r²] with E[r²] = r̄² (1 + p²/3) for radii uniform in [r̄(1−p), r̄(1+p)].
fn grain_count(column: &Column, height: f64) -> usize {
    let r = 0.5 * column.disk_diameter;
    let mean_r2 = r * r * (1.0 + column.polydispersity.powi(2) / 3.0);
    let mean_area: f64 = column.grains.iter().map(|g| g.fraction * g.disks as f64 * PI * mean_r2).sum();
    (column.preparation.fill_fraction * column.width * height / mean_area).ceil() as usize
}

/// Places the grains one by one at random positions in x ∈ [0, R_i], y ≥ 0, in a region tall
/// enough for the loose fraction, rejecting overlaps. Returns the grains and the region's top.
///
/// The loose fraction is a target: walls exclude a band of about a grain length, and aligned
/// grains jam earlier, so in a narrow column the last grains may find no room. A grain that
/// finds none in [`RSA_ATTEMPTS`] attempts makes the region one grain length taller, up to
/// twice its height (with N(0.3, 0.1) rad in a 4 cm column, 5 seeds of 20 needed it); beyond
/// that the loose fraction is refused.
fn random_sequential_addition(column: &Column, height: f64, rng: &mut ChaCha8Rng, path: &Path) -> Result<(Vec<PackedGrain>, f64), SceneError> {
    let n = grain_count(column, height);
    let target_top = height * column.preparation.fill_fraction / column.preparation.loose_fraction;
    let mut top = target_top;
    let orientation = Normal::new(column.orientation.mean, column.orientation.std).expect("validated: finite mean, std ≥ 0");
    let r_nominal = 0.5 * column.disk_diameter;
    let longest = column.grains.iter().map(|g| g.disks).max().unwrap_or(1) as f64 * column.disk_diameter * (1.0 + column.polydispersity);
    let mut placed = SpatialBins::new(longest);
    let mut grains = Vec::with_capacity(n);
    for index in 0..n {
        let disks_per_grain = draw_class(column, rng);
        let r = r_nominal * (1.0 + column.polydispersity * rng.random_range(-1.0..=1.0));
        let angle = fold_orientation(orientation.sample(rng));
        let local = collinear_clump(disks_per_grain as usize, r);
        let half = rotate(local[local.len() - 1], angle).abs() + Vec2::repeat(r);
        if 2.0 * half.x > column.width {
            return Err(SceneError::Preparation { path: path.to_path_buf(), key: "column.width".into(), message: format!("a grain of {disks_per_grain} disks at angle {angle:.3} rad does not fit in the column width") });
        }
        let mut attempt = 0;
        let centre = loop {
            attempt += 1;
            if attempt > RSA_ATTEMPTS {
                if top + longest > 2.0 * target_top {
                    return Err(SceneError::Preparation {
                        path: path.to_path_buf(),
                        key: "column.preparation.loose_fraction".into(),
                        message: format!("random sequential addition could not place grain {index} of {n} without overlap in {RSA_ATTEMPTS} attempts, in a region grown to twice the height of the loose fraction; lower the loose fraction"),
                    });
                }
                top += longest;
                attempt = 1;
            }
            let c = Vec2::new(rng.random_range(half.x..=column.width - half.x), rng.random_range(half.y..=top.max(2.0 * half.y) - half.y));
            let disks: Vec<(Vec2, f64)> = local.iter().map(|&x| (c + rotate(x, angle), r)).collect();
            if placed.clear_of(&disks) {
                placed.insert(&disks);
                break c;
            }
        };
        grains.push(PackedGrain {
            position: centre.into(),
            angle,
            velocity: [0.0, 0.0],
            angular_velocity: 0.0,
            disks: local.iter().map(|x| PackedDisk { offset: (*x).into(), radius: r }).collect(),
        });
    }
    Ok((grains, top))
}

fn draw_class(column: &Column, rng: &mut ChaCha8Rng) -> u32 {
    let u: f64 = rng.random_range(0.0..1.0);
    let mut acc = 0.0;
    for g in &column.grains {
        acc += g.fraction;
        if u < acc {
            return g.disks;
        }
    }
    column.grains[column.grains.len() - 1].disks
}

/// Placed disks binned by a coarse square grid (bins as large as the longest grain).
struct SpatialBins {
    h: f64,
    bins: std::collections::BTreeMap<(i64, i64), Vec<(Vec2, f64)>>,
}

impl SpatialBins {
    fn new(h: f64) -> Self {
        Self { h, bins: Default::default() }
    }

    fn key(&self, x: Vec2) -> (i64, i64) {
        ((x.x / self.h).floor() as i64, (x.y / self.h).floor() as i64)
    }

    fn clear_of(&self, disks: &[(Vec2, f64)]) -> bool {
        disks.iter().all(|&(x, r)| {
            let (i, j) = self.key(x);
            (i - 1..=i + 1).all(|a| {
                (j - 1..=j + 1).all(|b| self.bins.get(&(a, b)).is_none_or(|v| v.iter().all(|&(y, ry)| (x - y).norm() >= r + ry)))
            })
        })
    }

    fn insert(&mut self, disks: &[(Vec2, f64)]) {
        for &d in disks {
            let k = self.key(d.0);
            self.bins.entry(k).or_default().push(d);
        }
    }
}
