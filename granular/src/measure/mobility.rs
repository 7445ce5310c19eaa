//! Run-out of a collapsed column: right-most edge of the largest connected cluster of grains.

use crate::dynamics::Bodies;
use crate::geometry::disk_disk;
use crate::pipeline::World;
use serde::Serialize;

/// Mobility of the deposit, R* = (R_f − R_i)/R_i.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Mobility {
    /// Initial column width (m).
    pub r_i: f64,
    /// Right-most disk edge of the largest cluster (m).
    pub r_f: f64,
    pub r_star: f64,
    /// Highest disk edge of the largest cluster (m).
    pub height: f64,
    /// Grains in the largest cluster, and in all.
    pub cluster_grains: usize,
    pub grains: usize,
}

impl Mobility {
    /// Measures the deposit of `world` against the initial width `r_i`. Two grains are linked
    /// when two of their disks are closer than `link_gap` (m); ejected grains, not linked to the
    /// main mass, are excluded (Coppin et al. 2022, §3).
    pub fn measure(world: &World, r_i: f64, link_gap: f64) -> Self {
        let cluster = largest_cluster(world, link_gap);
        let (mut r_f, mut height) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (i, x) in world.disks.world.iter().enumerate() {
            if cluster[world.disks.body[i] as usize] {
                r_f = r_f.max(x.x + world.disks.radius[i]);
                height = height.max(x.y + world.disks.radius[i]);
            }
        }
        Self {
            r_i,
            r_f,
            r_star: (r_f - r_i) / r_i,
            height,
            cluster_grains: cluster.iter().filter(|&&c| c).count(),
            grains: dynamic_count(&world.bodies),
        }
    }
}

fn dynamic_count(bodies: &Bodies) -> usize {
    (0..bodies.len()).filter(|&k| bodies.is_dynamic(k)).count()
}

/// Membership (per body) of the largest connected component of the grain contact graph, with
/// an edge between two grains having disks closer than `link_gap`. Union–find over the broad
/// phase's candidate disk pairs (which include every pair within the alert distance).
pub fn largest_cluster(world: &World, link_gap: f64) -> Vec<bool> {
    let n = world.bodies.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut k: usize) -> usize {
        while parent[k] != k {
            parent[k] = parent[parent[k]];
            k = parent[k];
        }
        k
    }
    let d = &world.disks;
    for cand in &world.broad.candidates {
        if let crate::dynamics::ContactKey::DiskDisk { disk, other } = cand.key {
            let (i, j) = (disk as usize, other as usize);
            if disk_disk(d.world[i], d.radius[i], d.world[j], d.radius[j]).gap < link_gap {
                let (a, b) = (root(&mut parent, d.body[i] as usize), root(&mut parent, d.body[j] as usize));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut size = vec![0usize; n];
    for k in 0..n {
        if world.bodies.is_dynamic(k) {
            let r = root(&mut parent, k);
            size[r] += 1;
        }
    }
    // Ties go to the lowest root index, so the choice is deterministic.
    let best = (0..n).max_by_key(|&k| (size[k], std::cmp::Reverse(k))).unwrap_or(0);
    (0..n).map(|k| world.bodies.is_dynamic(k) && root(&mut parent, k) == best).collect()
}
