//! VTK XML series for ParaView: grains as points, contact forces as lines, walls as lines.
//!
//! Layout of `DIR/vtk/`: `walls.vtp`, `particles_NNNNNN.vtp` and `contacts_NNNNNN.vtp` per
//! frame, and the collections `particles.pvd` and `contacts.pvd` that give each frame its time.
//! Files are uncompressed (vtkio's zlib output is broken in 0.6.3) and each one is written to
//! `NAME.tmp`, then renamed, so that a crash never leaves a half-written file behind.

use crate::dynamics::{Bodies, Contact, ContactKey};
use crate::geometry::{perp, Vec2};
use crate::measure::fold_orientation;
use crate::pipeline::World;
use schemas::files::{PvdSeries, WriteError};
use std::path::{Path, PathBuf};
use vtkio::model::{Attribute, Attributes, ByteOrder, DataSet, IOBuffer, PolyDataPiece, Version, VertexNumbers, Vtk};

/// A failure to write VTK output, naming the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum VtkError {
    /// Creating, writing or renaming a file or directory failed.
    #[error(transparent)]
    Io(#[from] WriteError),
    /// vtkio could not encode a data set.
    #[error("cannot encode VTK data for {path}: {source}")]
    Encode {
        /// The file that was to be written.
        path: PathBuf,
        /// What vtkio reported.
        #[source]
        source: vtkio::Error,
    },
}

/// The two time series of a run, `particles` and `contacts`, with the frames written so far.
#[derive(Debug)]
pub struct VtkSeries {
    series: PvdSeries,
}

impl VtkSeries {
    /// Creates `dir/vtk` (and its parents) for a new series with no frame yet.
    pub fn create(dir: &Path) -> Result<Self, VtkError> {
        Ok(Self { series: PvdSeries::create(dir, "vtp")? })
    }

    /// Number of frames written so far.
    pub fn frames(&self) -> usize {
        self.series.frames()
    }

    /// Time of the last frame written.
    pub fn last_time(&self) -> Option<f64> {
        self.series.last_time()
    }

    /// Writes `walls.vtp`: one line per active segment, with its index as cell data "segment".
    /// Call again to refresh it after walls move or a gate is removed.
    pub fn write_walls(&self, world: &World) -> Result<(), VtkError> {
        write_vtp(&self.series.dir().join("walls.vtp"), walls(world))
    }

    /// Writes frame number [`frames`](Self::frames) of both series at time `world.time`, then
    /// rewrites both collection files so that they list it.
    pub fn write_frame(&mut self, world: &World) -> Result<(), VtkError> {
        write_vtp(&self.series.next_file("particles"), particles(world))?;
        write_vtp(&self.series.next_file("contacts"), contacts(world))?;
        Ok(self.series.add_frame(world.time, &["particles", "contacts"])?)
    }
}

/// One point per disk with its radius, centre velocity, grain id, orientation and spin.
/// Grains are numbered 0..n over the dynamic bodies; a disk of a kinematic body has grain −1.
fn particles(world: &World) -> PolyDataPiece {
    let (bodies, disks) = (&world.bodies, &world.disks);
    let grain = grain_ids(bodies);
    let body = |i: usize| disks.body[i] as usize;
    let velocity: Vec<f64> = (0..disks.len())
        .flat_map(|i| {
            let k = body(i);
            let u = bodies.velocity[k] + perp(disks.world[i] - bodies.position[k]) * bodies.omega[k];
            [u.x, u.y, 0.0]
        })
        .collect();
    let ids: Vec<i32> = (0..disks.len()).map(|i| grain[body(i)]).collect();
    let angle: Vec<f64> = (0..disks.len()).map(|i| fold_orientation(bodies.angle[body(i)])).collect();
    let omega: Vec<f64> = (0..disks.len()).map(|i| bodies.omega[body(i)]).collect();
    PolyDataPiece {
        points: points(&disks.world),
        verts: Some(cells(disks.len(), 1)),
        data: Attributes {
            point: vec![
                Attribute::scalars("radius", 1).with_data(disks.radius.clone()),
                Attribute::vectors("velocity").with_data(velocity),
                Attribute::scalars("grain", 1).with_data(ids),
                Attribute::scalars("angle", 1).with_data(angle),
                Attribute::scalars("angular_velocity", 1).with_data(omega),
            ],
            cell: Vec::new(),
        },
        ..Default::default()
    }
}

/// Index of each body among the dynamic bodies, −1 for kinematic bodies.
fn grain_ids(bodies: &Bodies) -> Vec<i32> {
    let mut next = 0;
    (0..bodies.len())
        .map(|k| {
            if bodies.is_dynamic(k) {
                next += 1;
                next - 1
            } else {
                -1
            }
        })
        .collect()
}

/// One line per contact with a positive normal impulse, from the disk centre to the other disk's
/// centre or to the contact point on the wall, with the mean forces R = P/Δt of the last sub-step.
fn contacts(world: &World) -> PolyDataPiece {
    let active: Vec<&Contact> = world.contacts.iter().filter(|c| c.impulse_n > 0.0).collect();
    let ends: Vec<Vec2> = active.iter().flat_map(|c| contact_ends(world, c)).collect();
    let normals: Vec<f64> = active.iter().flat_map(|c| [c.normal.x, c.normal.y, 0.0]).collect();
    let force = |impulse: fn(&Contact) -> f64| active.iter().map(|c| impulse(c) / world.last_dt).collect::<Vec<f64>>();
    PolyDataPiece {
        points: points(&ends),
        lines: Some(cells(active.len(), 2)),
        data: Attributes {
            point: Vec::new(),
            cell: vec![
                Attribute::scalars("normal_force", 1).with_data(force(|c| c.impulse_n)),
                Attribute::scalars("tangential_force", 1).with_data(force(|c| c.impulse_t)),
                Attribute::vectors("normal").with_data(normals),
            ],
        },
        ..Default::default()
    }
}

/// The two end points of a contact's line.
fn contact_ends(world: &World, c: &Contact) -> [Vec2; 2] {
    let x = &world.disks.world;
    match c.key {
        ContactKey::DiskDisk { disk, other } => [x[disk as usize], x[other as usize]],
        ContactKey::DiskSegment { disk, .. } => [x[disk as usize], c.point],
    }
}

/// One line per active segment between its world end points; cell data "segment" is its index.
fn walls(world: &World) -> PolyDataPiece {
    let segments = &world.segments;
    let ids: Vec<u32> = (0..segments.len()).filter(|&s| segments.active[s]).map(|s| s as u32).collect();
    let ends: Vec<Vec2> = ids
        .iter()
        .flat_map(|&s| {
            let (p0, p1) = segments.world(s as usize, &world.bodies);
            [p0, p1]
        })
        .collect();
    PolyDataPiece {
        points: points(&ends),
        lines: Some(cells(ids.len(), 2)),
        data: Attributes { point: Vec::new(), cell: vec![Attribute::scalars("segment", 1).with_data(ids)] },
        ..Default::default()
    }
}

/// 3D coordinates (z = 0) of 2D points.
fn points(xs: &[Vec2]) -> IOBuffer {
    xs.iter().flat_map(|x| [x.x, x.y, 0.0]).collect::<Vec<f64>>().into()
}

/// `n` cells of `size` consecutive points each: cell c is points c·size .. (c+1)·size.
fn cells(n: usize, size: usize) -> VertexNumbers {
    VertexNumbers::XML { connectivity: (0..(n * size) as u64).collect(), offsets: (1..=n as u64).map(|c| c * size as u64).collect() }
}

/// Encodes `piece` as uncompressed XML PolyData and writes it atomically to `path`.
fn write_vtp(path: &Path, piece: PolyDataPiece) -> Result<(), VtkError> {
    let vtk = Vtk {
        version: Version::new((1, 0)),
        title: String::new(),
        byte_order: ByteOrder::LittleEndian,
        data: DataSet::inline(piece),
        file_path: None,
    };
    let mut bytes = Vec::new();
    vtk.write_xml(&mut bytes).map_err(|source| VtkError::Encode { path: path.to_owned(), source })?;
    write_atomic(path, &bytes)
}

/// [`schemas::files::write_atomic`], with the error naming the file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), VtkError> {
    schemas::files::write_atomic(path, bytes).map_err(|source| WriteError { path: path.to_owned(), source }.into())
}
