//! Broad phase: a Verlet list of candidate pairs built with a uniform cell grid.
//!
//! Candidates are every disk pair (and disk–segment pair) whose gap is below
//! `cutoff = alert + margin`. The list stays valid until some disk or wall has moved by more
//! than `margin / 2` since it was built (two shapes then approach by at most `margin`),
//! so it is rebuilt only then. Candidates carry the forces used to warm-start the solver.

use crate::dynamics::{Bodies, ContactKey, Disks, Segments};
use crate::geometry::{disk_segment, Vec2};
use serde::{Deserialize, Serialize};

/// A pair that may come into contact before the next rebuild, with its last contact force.
/// The force R = P/Δt (N/m), not the impulse, is kept so that a warm start stays right when the
/// sub-step changes: P_start = R_prev Δt.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub key: ContactKey,
    pub force_n: f64,
    pub force_t: f64,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct BroadPhase {
    /// Candidates sorted by key.
    pub candidates: Vec<Candidate>,
    /// Extra distance beyond the alert distance kept in the list (m).
    pub margin: f64,
    /// Disk centres and segment-body positions when the list was built.
    disk_reference: Vec<Vec2>,
    segment_reference: Vec<Vec2>,
    /// Forces a rebuild at the next query (a segment was removed, say).
    stale: bool,
    pub rebuilds: u64,
}

impl BroadPhase {
    pub fn new(margin: f64) -> Self {
        Self { margin, stale: true, ..Self::default() }
    }

    pub fn invalidate(&mut self) {
        self.stale = true;
    }

    /// Whether any disk or wall moved by more than margin/2 since the last build.
    pub fn needs_rebuild(&self, disks: &Disks, segments: &Segments, bodies: &Bodies) -> bool {
        if self.stale || self.disk_reference.len() != disks.len() {
            return true;
        }
        let limit2 = (0.5 * self.margin).powi(2);
        disks.world.iter().zip(&self.disk_reference).any(|(x, x0)| (x - x0).norm_squared() > limit2)
            || segments
                .body
                .iter()
                .zip(&self.segment_reference)
                .any(|(&k, x0)| (bodies.position[k as usize] - x0).norm_squared() > limit2)
    }

    /// Rebuilds the candidate list for gaps below `alert + margin`, carrying over the forces
    /// of pairs that were already candidates.
    pub fn rebuild(&mut self, disks: &Disks, segments: &Segments, bodies: &Bodies, alert: f64) {
        let cutoff = alert + self.margin;
        let mut fresh = Vec::with_capacity(self.candidates.len().max(4 * disks.len()));
        if !disks.is_empty() {
            let grid = CellGrid::new(&disks.world, 2.0 * disks.max_radius() + cutoff);
            grid.disk_pairs(disks, cutoff, &mut fresh);
            for s in 0..segments.len() {
                if segments.active[s] {
                    let (p0, p1) = segments.world(s, bodies);
                    grid.segment_pairs(s, p0, p1, disks, cutoff, &mut fresh);
                }
            }
        }
        fresh.sort_unstable_by_key(|c| c.key);
        carry_forces(&self.candidates, &mut fresh);
        self.candidates = fresh;
        self.disk_reference = disks.world.clone();
        self.segment_reference = segments.body.iter().map(|&k| bodies.position[k as usize]).collect();
        self.stale = false;
        self.rebuilds += 1;
    }
}

/// Copies forces from `old` to the candidates of `fresh` with the same key (both sorted).
pub(super) fn carry_forces(old: &[Candidate], fresh: &mut [Candidate]) {
    let mut i = 0;
    for c in fresh.iter_mut() {
        while i < old.len() && old[i].key < c.key {
            i += 1;
        }
        if i < old.len() && old[i].key == c.key {
            c.force_n = old[i].force_n;
            c.force_t = old[i].force_t;
        }
    }
}

/// Disks binned into square cells of side `h` (counting sort: `start` indexes `order`).
struct CellGrid {
    origin: Vec2,
    h: f64,
    nx: usize,
    ny: usize,
    start: Vec<u32>,
    order: Vec<u32>,
}

impl CellGrid {
    fn new(points: &[Vec2], h: f64) -> Self {
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        // Keep the grid within a few cells per disk even if a few grains fly far away.
        let mut h = h;
        // Counted in f64: a grain flung to 1e30 m must not overflow the count (a non-finite
        // extent gives one cell, and the run's breakdown check reports the state).
        let cells = |h: f64| ((hi.x - lo.x) / h + 1.0) * ((hi.y - lo.y) / h + 1.0);
        while cells(h) > (16 * points.len() + 1024) as f64 {
            h *= 2.0;
        }
        let nx = ((hi.x - lo.x) / h) as usize + 1;
        let ny = ((hi.y - lo.y) / h) as usize + 1;
        let mut grid = Self { origin: lo, h, nx, ny, start: vec![0; nx * ny + 1], order: vec![0; points.len()] };
        let cell_of: Vec<usize> = points.iter().map(|p| grid.cell(*p)).collect();
        for &c in &cell_of {
            grid.start[c + 1] += 1;
        }
        for c in 0..nx * ny {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        for (i, &c) in cell_of.iter().enumerate() {
            grid.order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid
    }

    fn coords(&self, p: Vec2) -> (usize, usize) {
        let ix = (((p.x - self.origin.x) / self.h).max(0.0) as usize).min(self.nx - 1);
        let iy = (((p.y - self.origin.y) / self.h).max(0.0) as usize).min(self.ny - 1);
        (ix, iy)
    }

    fn cell(&self, p: Vec2) -> usize {
        let (ix, iy) = self.coords(p);
        iy * self.nx + ix
    }

    fn members(&self, ix: usize, iy: usize) -> &[u32] {
        let c = iy * self.nx + ix;
        &self.order[self.start[c] as usize..self.start[c + 1] as usize]
    }

    /// Disk pairs of different bodies with |x_i − x_j| − r_i − r_j < cutoff, each pair once.
    fn disk_pairs(&self, disks: &Disks, cutoff: f64, out: &mut Vec<Candidate>) {
        for iy in 0..self.ny {
            for ix in 0..self.nx {
                let here = self.members(ix, iy);
                // This cell with itself, then the half-neighbourhood (E, NW, N, NE).
                for (k, &i) in here.iter().enumerate() {
                    for &j in &here[k + 1..] {
                        push_disk_pair(disks, i, j, cutoff, out);
                    }
                }
                let neighbours = [(1isize, 0isize), (-1, 1), (0, 1), (1, 1)];
                for (dx, dy) in neighbours {
                    let (jx, jy) = (ix as isize + dx, iy as isize + dy);
                    if jx < 0 || jx >= self.nx as isize || jy >= self.ny as isize {
                        continue;
                    }
                    for &i in here {
                        for &j in self.members(jx as usize, jy as usize) {
                            push_disk_pair(disks, i, j, cutoff, out);
                        }
                    }
                }
            }
        }
    }

    /// Disks within `cutoff` of segment `s` = [p0, p1].
    fn segment_pairs(&self, s: usize, p0: Vec2, p1: Vec2, disks: &Disks, cutoff: f64, out: &mut Vec<Candidate>) {
        let reach = Vec2::repeat(disks.max_radius() + cutoff);
        let (x0, y0) = self.coords(p0.inf(&p1) - reach);
        let (x1, y1) = self.coords(p0.sup(&p1) + reach);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for &i in self.members(ix, iy) {
                    let d = i as usize;
                    if disk_segment(disks.world[d], disks.radius[d], p0, p1).gap < cutoff {
                        out.push(Candidate {
                            key: ContactKey::DiskSegment { disk: i, segment: s as u32 },
                            force_n: 0.0,
                            force_t: 0.0,
                        });
                    }
                }
            }
        }
    }
}

#[inline]
fn push_disk_pair(disks: &Disks, i: u32, j: u32, cutoff: f64, out: &mut Vec<Candidate>) {
    let (a, b) = (i as usize, j as usize);
    if disks.body[a] == disks.body[b] {
        return;
    }
    let reach = disks.radius[a] + disks.radius[b] + cutoff;
    if (disks.world[a] - disks.world[b]).norm_squared() < reach * reach {
        let (disk, other) = if i < j { (i, j) } else { (j, i) };
        out.push(Candidate { key: ContactKey::DiskDisk { disk, other }, force_n: 0.0, force_t: 0.0 });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grain flung far away (or to a non-finite place) coarsens the grid instead of
    /// overflowing its cell count; every point stays binned.
    #[test]
    fn far_and_non_finite_points_are_binned_without_overflow() {
        for far in [Vec2::new(1e30, 1e30), Vec2::new(f64::NAN, 0.0), Vec2::new(f64::INFINITY, 1.0)] {
            let points = [Vec2::new(0.0, 0.0), Vec2::new(1e-3, 2e-3), far];
            let grid = CellGrid::new(&points, 1e-3);
            assert_eq!(grid.order.len(), 3);
            assert_eq!(*grid.start.last().unwrap(), 3);
        }
    }
}
