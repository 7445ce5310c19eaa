//! VTK XML series of the fluid for ParaView.
//!
//! Layout of `DIR/vtk/`: `fluid_NNNNNN.vtu` per frame (an UnstructuredGrid of the mesh's
//! triangles, VTK cell type 5, with point data "velocity" (superficial, 3 components, z = 0),
//! "interstitial_velocity" (v/φ), "pressure" and "porosity"), and the collection `fluid.pvd`,
//! rewritten after every frame, that gives each frame its time. Files are uncompressed (vtkio's
//! zlib output is broken in 0.6.3) and each one is written to `NAME.tmp`, then renamed.

use super::write_atomic;
use crate::solver::Fluid;
use schemas::files::{PvdSeries, WriteError};
use std::fs;
use std::path::{Path, PathBuf};
use vtkio::model::{Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version, VertexNumbers, Vtk};

/// A failure to write VTK output, naming the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum VtkError {
    #[error(transparent)]
    Io(#[from] WriteError),
    #[error("cannot encode VTK data for {path}: {source}", path = .path.display())]
    Encode { path: PathBuf, source: vtkio::Error },
}

/// The fluid's time series, `fluid`, with the frames written so far.
#[derive(Debug)]
pub struct VtkSeries {
    series: PvdSeries,
}

impl VtkSeries {
    /// Creates `dir/vtk` (and its parents) for a new series with no frame yet; the frames and
    /// collection of an earlier run into the same folder are removed (other files are kept).
    pub fn create(dir: &Path) -> Result<Self, VtkError> {
        let series = PvdSeries::create(dir, "vtu")?;
        let dir = series.dir();
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| VtkError::from(WriteError { path, source })
        };
        for entry in fs::read_dir(dir).map_err(io(dir))? {
            let path = entry.map_err(io(dir))?.path();
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let name = name.strip_suffix(".tmp").unwrap_or(&name);
            let frame = name.strip_prefix("fluid_").and_then(|n| n.strip_suffix(".vtu")).is_some_and(|n| n.len() == 6 && n.bytes().all(|b| b.is_ascii_digit()));
            if frame || name == "fluid.pvd" {
                fs::remove_file(&path).map_err(io(&path))?;
            }
        }
        Ok(Self { series })
    }

    /// Number of frames written so far.
    pub fn frames(&self) -> usize {
        self.series.frames()
    }

    /// Time of the last frame written.
    pub fn last_time(&self) -> Option<f64> {
        self.series.last_time()
    }

    /// Writes frame number [`frames`](Self::frames) at time `fluid.time`, then rewrites
    /// `fluid.pvd` so that it lists it.
    pub fn write_frame(&mut self, fluid: &Fluid) -> Result<(), VtkError> {
        let path = self.series.next_file("fluid");
        let vtk = Vtk { version: Version::new((1, 0)), title: String::new(), byte_order: ByteOrder::LittleEndian, data: DataSet::inline(piece(fluid)), file_path: None };
        let mut bytes = Vec::new();
        vtk.write_xml(&mut bytes).map_err(|source| VtkError::Encode { path: path.clone(), source })?;
        write(&path, &bytes)?;
        Ok(self.series.add_frame(fluid.time, &["fluid"])?)
    }
}

/// The mesh's triangles with the nodal fields.
fn piece(fluid: &Fluid) -> UnstructuredGridPiece {
    let mesh = &fluid.mesh;
    let n = mesh.nodes.len();
    let points: Vec<f64> = mesh.nodes.iter().flat_map(|x| [x[0], x[1], 0.0]).collect();
    let connectivity: Vec<u64> = mesh.triangles.iter().flat_map(|t| t.map(u64::from)).collect();
    let offsets: Vec<u64> = (1..=mesh.triangles.len() as u64).map(|c| 3 * c).collect();
    let velocity: Vec<f64> = (0..n).flat_map(|m| fluid.velocity(m).into_iter().chain([0.0])).collect();
    let interstitial: Vec<f64> = (0..n).flat_map(|m| fluid.velocity(m).map(|v| v / fluid.phi[m]).into_iter().chain([0.0])).collect();
    let pressure: Vec<f64> = (0..n).map(|m| fluid.pressure(m)).collect();
    UnstructuredGridPiece {
        points: points.into(),
        cells: Cells { cell_verts: VertexNumbers::XML { connectivity, offsets }, types: vec![CellType::Triangle; mesh.triangles.len()] },
        data: Attributes {
            point: vec![
                Attribute::vectors("velocity").with_data(velocity),
                Attribute::vectors("interstitial_velocity").with_data(interstitial),
                Attribute::scalars("pressure", 1).with_data(pressure),
                Attribute::scalars("porosity", 1).with_data(fluid.phi.clone()),
            ],
            cell: Vec::new(),
        },
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), VtkError> {
    write_atomic(path, bytes).map_err(|source| WriteError { path: path.to_path_buf(), source }.into())
}
