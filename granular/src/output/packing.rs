//! Packing files: the grains of a run and the contact forces that hold them, as JSON (format
//! documented in `docs/packing.md`), so that a column settled once can start many collapses.

use crate::dynamics::ContactKey;
use crate::geometry::{rotate, Vec2};
use crate::pipeline::{Candidate, World};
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
    /// The force network: every pair with a non-zero contact force (optional, default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub contacts: Vec<PackedContact>,
}

/// The contact force (N/m) between disk `disk` of grain `grain` and `other`: R_n along the normal
/// n from `other` toward the disk (≥ 0, pushing them apart) and R_t along t = n⊥ (n rotated by
/// +90°). A world built from the packing starts its first step from these forces (its warm
/// start), as a world that goes on from the step they were taken at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackedContact {
    pub grain: usize,
    pub disk: usize,
    pub other: ContactOther,
    pub normal_force: f64,
    pub tangential_force: f64,
}

/// The other side of a [`PackedContact`]: a disk of another grain, or a wall of the box
/// (0 floor, 1 left wall, 2 right wall, 3 gate).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ContactOther {
    Disk { grain: usize, disk: usize },
    Wall(usize),
}

/// The walls a world built from a packing has ([`ContactOther::Wall`]).
pub const WALLS: usize = 4;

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
        let mut disk_of = vec![None; world.disks.len()];
        for (i, slot) in disk_of.iter_mut().enumerate() {
            if let Some(g) = index[world.disks.body[i] as usize] {
                *slot = Some((g, grains[g].disks.len()));
                grains[g].disks.push(PackedDisk { offset: world.disks.offset[i].into(), radius: world.disks.radius[i] });
            }
        }
        let contacts = world
            .broad
            .candidates
            .iter()
            .filter(|c| c.force_n != 0.0 || c.force_t != 0.0)
            .filter_map(|c| {
                let (disk, other) = match c.key {
                    ContactKey::DiskDisk { disk, other } => (disk, disk_of[other as usize].map(|(grain, disk)| ContactOther::Disk { grain, disk })?),
                    ContactKey::DiskSegment { disk, segment } => (disk, ContactOther::Wall(segment as usize)),
                };
                let (grain, disk) = disk_of[disk as usize]?;
                Some(PackedContact { grain, disk, other, normal_force: c.force_n, tangential_force: c.force_t })
            })
            .collect();
        Self { format: FORMAT.into(), version: VERSION, grains, contacts }
    }

    /// The grains `order` (indices into this packing) in that order, with the contacts among
    /// them renumbered; the contacts of grains left out are dropped.
    pub fn reorder(&self, order: &[usize]) -> Self {
        let mut new = vec![None; self.grains.len()];
        for (n, &g) in order.iter().enumerate() {
            new[g] = Some(n);
        }
        let contacts = self
            .contacts
            .iter()
            .filter_map(|c| {
                let other = match c.other {
                    ContactOther::Disk { grain, disk } => ContactOther::Disk { grain: new[grain]?, disk },
                    ContactOther::Wall(w) => ContactOther::Wall(w),
                };
                Some(PackedContact { grain: new[c.grain]?, other, ..c.clone() })
            })
            .collect();
        Self { format: self.format.clone(), version: self.version, grains: order.iter().map(|&g| self.grains[g].clone()).collect(), contacts }
    }

    /// The contacts as the broad phase's candidates of a world whose disks are numbered grain by
    /// grain in this packing's order, sorted by key. Swapping the two disks of a pair (the key has
    /// the smaller first) flips its normal, its tangent and the body each force acts on, which
    /// leaves (R_n, R_t) as they were.
    pub fn candidates(&self) -> Vec<Candidate> {
        let mut first = Vec::with_capacity(self.grains.len());
        let mut next = 0u32;
        for g in &self.grains {
            first.push(next);
            next += g.disks.len() as u32;
        }
        let mut list: Vec<Candidate> = self
            .contacts
            .iter()
            .map(|c| {
                let disk = first[c.grain] + c.disk as u32;
                let key = match c.other {
                    ContactOther::Disk { grain, disk: d } => {
                        let other = first[grain] + d as u32;
                        ContactKey::DiskDisk { disk: disk.min(other), other: disk.max(other) }
                    }
                    ContactOther::Wall(w) => ContactKey::DiskSegment { disk, segment: w as u32 },
                };
                Candidate { key, force_n: c.normal_force, force_t: c.tangential_force }
            })
            .collect();
        list.sort_unstable_by_key(|c| c.key);
        list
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
        for (k, c) in packing.contacts.iter().enumerate() {
            let disk_exists = |grain: usize, disk: usize| packing.grains.get(grain).is_some_and(|g| disk < g.disks.len());
            let other_ok = match c.other {
                ContactOther::Disk { grain, disk } => disk_exists(grain, disk) && grain != c.grain,
                ContactOther::Wall(w) => w < WALLS,
            };
            if !disk_exists(c.grain, c.disk) || !other_ok {
                return Err(format!("contacts[{k}]: expected a disk of a grain of the packing against a disk of another grain or a wall 0..{WALLS}, found grain {} disk {} against {:?}", c.grain, c.disk, c.other));
            }
            if !(c.normal_force >= 0.0 && c.normal_force.is_finite() && c.tangential_force.is_finite()) {
                return Err(format!("contacts[{k}]: expected a finite normal_force ≥ 0 and a finite tangential_force (N/m), found {} and {}", c.normal_force, c.tangential_force));
            }
        }
        Ok(packing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grain(disks: usize) -> PackedGrain {
        PackedGrain { position: [0.0; 2], angle: 0.0, velocity: [0.0; 2], angular_velocity: 0.0, disks: vec![PackedDisk { offset: [0.0; 2], radius: 1e-3 }; disks] }
    }

    fn contact(grain: usize, disk: usize, other: ContactOther, normal_force: f64) -> PackedContact {
        PackedContact { grain, disk, other, normal_force, tangential_force: -0.1 * normal_force }
    }

    fn pair(disk: u32, other: u32, force_n: f64) -> Candidate {
        Candidate { key: ContactKey::DiskDisk { disk, other }, force_n, force_t: -0.1 * force_n }
    }

    /// Grains A (disks 0, 1), B (2) and C (3, 4, 5) put in the order C, A, B have the disks
    /// C (0, 1, 2), A (3, 4) and B (5): each contact keeps its forces under its new disk numbers,
    /// the smaller first, and the list comes sorted by key; with B left out, its contacts go.
    #[test]
    fn contacts_follow_their_grains_into_a_new_order() {
        let contacts = vec![
            contact(0, 1, ContactOther::Disk { grain: 1, disk: 0 }, 1.0),
            contact(1, 0, ContactOther::Disk { grain: 2, disk: 2 }, 2.0),
            contact(2, 1, ContactOther::Wall(0), 3.0),
        ];
        let packing = Packing { format: FORMAT.into(), version: VERSION, grains: vec![grain(2), grain(1), grain(3)], contacts };
        let wall = Candidate { key: ContactKey::DiskSegment { disk: 1, segment: 0 }, force_n: 3.0, force_t: -0.1 * 3.0 };
        assert_eq!(packing.reorder(&[2, 0, 1]).candidates(), vec![pair(2, 5, 2.0), pair(4, 5, 1.0), wall]);
        assert_eq!(packing.reorder(&[2, 0]).candidates(), vec![wall]);
    }

    /// A world's force network goes into the packing by grain and disk and comes back onto the
    /// same pairs: [`Packing::candidates`] is the world's list of loaded pairs.
    #[test]
    fn the_force_network_of_a_world_round_trips() {
        use crate::dynamics::{SolverMethod, SolverSettings};
        use crate::pipeline::{FrictionTable, WorldSettings};
        let solver = SolverSettings::new(SolverMethod::Queue, 1e-6, 300);
        let settings = WorldSettings { solver, alert_distance: 1e-4, max_halvings: 4, max_displacement_fraction: 0.125, min_substeps: 1 };
        let mut world = World::empty(FrictionTable::new(1), Vec2::new(0.0, -9.81), settings);
        world.add_wall(Vec2::new(-0.1, 0.0), Vec2::new(0.1, 0.0), 0);
        let rod: Vec<(Vec2, f64)> = (0..3).map(|i| (Vec2::new(2e-3 * i as f64, 0.0), 1e-3)).collect();
        world.add_grain(Vec2::new(-2e-3, 1e-3), 0.0, &rod, 2000.0, 0);
        world.add_grain(Vec2::new(-2e-3, 3e-3), 0.0, &rod, 2000.0, 0);
        for _ in 0..20 {
            world.advance(1e-3);
        }
        let loaded: Vec<Candidate> = world.broad.candidates.iter().copied().filter(|c| c.force_n != 0.0 || c.force_t != 0.0).collect();
        assert!(loaded.len() >= 4, "a stack of two rods on the floor: {loaded:?}");
        assert_eq!(Packing::from_world(&world).candidates(), loaded);
    }
}
