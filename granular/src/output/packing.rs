//! Packing files: the grains of a run as JSON (format documented in `docs/packing.md`), so that a
//! column settled once can start many collapses.

use crate::geometry::{rotate, Vec2};
use crate::pipeline::World;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const FORMAT: &str = "grainflow-packing";
pub const VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Packing {
    /// Always `"grainflow-packing"`.
    pub format: String,
    pub version: u32,
    pub grains: Vec<PackedGrain>,
}

/// One rigid grain. Its disks are given in the grain frame, which sits at `position` (m) with
/// angle `angle` (rad); files written by Grainflow put the frame at the centre of mass.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackedGrain {
    pub position: [f64; 2],
    pub angle: f64,
    #[serde(default)]
    pub velocity: [f64; 2],
    #[serde(default)]
    pub angular_velocity: f64,
    pub disks: Vec<PackedDisk>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackedDisk {
    /// Centre in the grain frame (m).
    pub offset: [f64; 2],
    pub radius: f64,
}

impl PackedGrain {
    /// World centres and radii of the grain's disks.
    pub fn world_disks(&self) -> impl Iterator<Item = (Vec2, f64)> + '_ {
        let origin = Vec2::from(self.position);
        self.disks.iter().map(move |d| (origin + rotate(Vec2::from(d.offset), self.angle), d.radius))
    }
}

impl Packing {
    /// The dynamic bodies of `world` with their disks.
    pub fn from_world(world: &World) -> Self {
        let b = &world.bodies;
        let mut grains: Vec<PackedGrain> = (0..b.len())
            .filter(|&k| b.is_dynamic(k))
            .map(|k| PackedGrain {
                position: b.position[k].into(),
                angle: b.angle[k],
                velocity: b.velocity[k].into(),
                angular_velocity: b.omega[k],
                disks: Vec::new(),
            })
            .collect();
        let index: Vec<Option<usize>> = {
            let mut next = 0;
            (0..b.len()).map(|k| b.is_dynamic(k).then(|| { next += 1; next - 1 })).collect()
        };
        for i in 0..world.disks.len() {
            if let Some(g) = index[world.disks.body[i] as usize] {
                grains[g].disks.push(PackedDisk { offset: world.disks.offset[i].into(), radius: world.disks.radius[i] });
            }
        }
        Self { format: FORMAT.into(), version: VERSION, grains }
    }

    /// Writes the packing atomically (temporary file, then rename).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        crate::output::write_atomic(path, text.as_bytes())
    }

    /// Reads and checks a packing: format tag and version, at least one grain, every grain with
    /// disks of finite positive radius and finite coordinates. Errors name the file and the grain.
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read the packing: {e}"))?;
        let mut de = serde_json::Deserializer::from_str(&text);
        let packing: Packing = serde_path_to_error::deserialize(&mut de).map_err(|e| format!("key `{}`: {}", e.path(), e.inner()))?;
        if packing.format != FORMAT || packing.version != VERSION {
            return Err(format!("expected format \"{FORMAT}\" version {VERSION}, found \"{}\" version {}", packing.format, packing.version));
        }
        if packing.grains.is_empty() {
            return Err("key `grains`: expected at least one grain, found none".into());
        }
        for (g, grain) in packing.grains.iter().enumerate() {
            let finite = grain.position.iter().chain(&grain.velocity).all(|v| v.is_finite()) && grain.angle.is_finite() && grain.angular_velocity.is_finite();
            if !finite {
                return Err(format!("grain {g}: expected finite position, angle and velocities"));
            }
            if grain.disks.is_empty() {
                return Err(format!("grain {g}: expected at least one disk, found none"));
            }
            for (i, d) in grain.disks.iter().enumerate() {
                if !(d.radius > 0.0 && d.radius.is_finite() && d.offset.iter().all(|v| v.is_finite())) {
                    return Err(format!("grains[{g}].disks[{i}]: expected a finite offset and a radius > 0, found radius {}", d.radius));
                }
            }
        }
        Ok(packing)
    }
}
