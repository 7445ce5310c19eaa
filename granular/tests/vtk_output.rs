//! VTK output: the files of a two-frame series read back with vtkio, with VTK's own reader
//! (Python `vtk`) and as PVD collections.

use granular::dynamics::{ContactKey, SolverMethod, SolverSettings};
use granular::geometry::{collinear_clump, Vec2};
use granular::output::vtk::VtkSeries;
use granular::pipeline::{FrictionTable, World};
use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use vtkio::model::{Attribute, DataArray, DataSet, IOBuffer, PolyDataPiece, Vtk};

mod common;
#[path = "../../tests/support/vtk_check.rs"]
mod vtk_check;

const R: f64 = 1e-3;

/// A floor and a side wall, a disk and a 3-disk rod falling on the floor, and a removed gate.
/// Bodies: 0 floor, 1 disk (grain 0), 2 wall, 3 rod (grain 1), 4 gate.
fn world() -> World {
    let settings = common::world_settings(SolverSettings::new(SolverMethod::Queue, 1e-7, 2000), 1e-3);
    let mut friction = FrictionTable::new(1);
    friction.set(0, 0, 0.3);
    let mut w = World::empty(friction, Vec2::new(0.0, -9.81), settings);
    w.add_wall(Vec2::new(-0.02, 0.0), Vec2::new(0.02, 0.0), 0);
    w.add_grain(Vec2::new(0.0, 1.5 * R), 0.0, &[(Vec2::zeros(), R)], 1840.0, 0);
    w.add_wall(Vec2::new(-0.02, 0.0), Vec2::new(-0.02, 0.02), 0);
    let rod: Vec<(Vec2, f64)> = collinear_clump(3, R).into_iter().map(|x| (x, R)).collect();
    w.add_grain(Vec2::new(0.0, 3.6 * R), 3.0, &rod, 1840.0, 0);
    let gate = w.add_wall(Vec2::new(0.02, 0.0), Vec2::new(0.02, 0.02), 0);
    w.remove_segment(gate);
    w
}

/// Output directory of one test, emptied.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Writes the walls, frame 0 at rest before any step (no contact yet) and frame 1 after the
/// grains have landed; returns the world as it was at each frame.
fn write_series(dir: &Path) -> Vec<World> {
    let mut w = world();
    let mut series = VtkSeries::create(dir).expect("create series");
    series.write_walls(&w).expect("walls");
    let mut snapshots = Vec::new();
    for frame in 0..2 {
        if frame > 0 {
            for _ in 0..100 {
                w.advance(2e-3);
            }
        }
        series.write_frame(&w).expect("frame");
        snapshots.push(w.clone());
    }
    assert_eq!(series.frames(), 2);
    snapshots
}

fn piece(path: &Path) -> PolyDataPiece {
    let vtk = Vtk::import(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let DataSet::PolyData { pieces, .. } = vtk.data else { panic!("{}: not PolyData", path.display()) };
    vtk_check::inline_piece(path, pieces)
}

fn array<'a>(attributes: &'a [Attribute], name: &str) -> &'a DataArray {
    attributes
        .iter()
        .find_map(|a| match a {
            Attribute::DataArray(d) if d.name == name => Some(d),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no array {name}"))
}

fn values<T: vtkio::model::Scalar>(d: &DataArray, comp: usize) -> Vec<T> {
    assert_eq!(d.num_comp(), comp, "components of {}", d.name);
    d.data.clone().into_vec().unwrap_or_else(|| panic!("type of {}", d.name))
}

fn names(attributes: &[Attribute]) -> Vec<String> {
    attributes
        .iter()
        .map(|a| match a {
            Attribute::DataArray(d) => d.name.clone(),
            Attribute::Field { name, .. } => name.clone(),
        })
        .collect()
}

fn xyz(points: &IOBuffer) -> Vec<f64> {
    points.clone().cast_into().expect("points")
}

fn flat(xs: impl IntoIterator<Item = Vec2>) -> Vec<f64> {
    xs.into_iter().flat_map(|x| [x.x, x.y, 0.0]).collect()
}

fn check_particles(p: &PolyDataPiece, w: &World) {
    let n = w.disks.len();
    assert_eq!(xyz(&p.points), flat(w.disks.world.iter().copied()));
    assert_eq!(p.verts.as_ref().map(|v| v.num_cells()), Some(n));
    assert_eq!(names(&p.data.point), ["radius", "velocity", "grain", "angle", "angular_velocity"]);
    assert_eq!(values::<f64>(array(&p.data.point, "radius"), 1), w.disks.radius);
    assert_eq!(values::<i32>(array(&p.data.point, "grain"), 1), [0, 1, 1, 1]);
    let velocity = values::<f64>(array(&p.data.point, "velocity"), 3);
    let angle = values::<f64>(array(&p.data.point, "angle"), 1);
    let omega = values::<f64>(array(&p.data.point, "angular_velocity"), 1);
    for i in 0..n {
        let k = w.disks.body[i] as usize;
        let r = w.disks.world[i] - w.bodies.position[k];
        let u = w.bodies.velocity[k] + Vec2::new(-r.y, r.x) * w.bodies.omega[k];
        assert!((velocity[3 * i] - u.x).abs() < 1e-12 && (velocity[3 * i + 1] - u.y).abs() < 1e-12);
        assert_eq!(velocity[3 * i + 2], 0.0);
        assert!((-FRAC_PI_2..FRAC_PI_2).contains(&angle[i]), "angle {}", angle[i]);
        let turns = (w.bodies.angle[k] - angle[i]) / std::f64::consts::PI;
        assert!((turns - turns.round()).abs() < 1e-9, "angle {} of {}", angle[i], w.bodies.angle[k]);
        assert_eq!(omega[i], w.bodies.omega[k]);
    }
}

fn check_contacts(p: &PolyDataPiece, w: &World) {
    let active: Vec<_> = w.contacts.iter().filter(|c| c.impulse_n > 0.0).collect();
    let ends = active.iter().flat_map(|c| match c.key {
        ContactKey::DiskDisk { disk, other } => [w.disks.world[disk as usize], w.disks.world[other as usize]],
        ContactKey::DiskSegment { disk, .. } => [w.disks.world[disk as usize], c.point],
    });
    assert_eq!(xyz(&p.points), flat(ends));
    assert_eq!(p.lines.as_ref().map(|l| l.num_cells()), Some(active.len()));
    assert_eq!(names(&p.data.cell), ["normal_force", "tangential_force", "normal"]);
    let fn_: Vec<f64> = active.iter().map(|c| c.impulse_n / w.last_dt).collect();
    let ft: Vec<f64> = active.iter().map(|c| c.impulse_t / w.last_dt).collect();
    assert_eq!(values::<f64>(array(&p.data.cell, "normal_force"), 1), fn_);
    assert_eq!(values::<f64>(array(&p.data.cell, "tangential_force"), 1), ft);
    assert_eq!(values::<f64>(array(&p.data.cell, "normal"), 3), flat(active.iter().map(|c| c.normal)));
}

/// (timestep, file) of each data set of a PVD collection, in file order.
fn collection(path: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(path).expect("pvd");
    assert!(text.contains("<VTKFile type=\"Collection\"") && text.trim_end().ends_with("</VTKFile>"));
    let attr = |tag: &str, key: &str| -> String {
        let start = tag.find(&format!("{key}=\"")).expect(key) + key.len() + 2;
        tag[start..].split('"').next().expect(key).to_owned()
    };
    text.split("<DataSet ").skip(1).map(|tag| (attr(tag, "timestep").parse().expect("timestep"), attr(tag, "file"))).collect()
}

#[test]
fn series_reads_back_with_vtkio() {
    let dir = scratch("vtk_vtkio");
    let worlds = write_series(&dir);
    let vtk = dir.join("vtk");
    assert!(worlds[0].contacts.is_empty(), "frame 0 should have no contact");
    assert!(worlds[1].contacts.iter().any(|c| c.impulse_n > 0.0 && matches!(c.key, ContactKey::DiskDisk { .. })));
    assert!(worlds[1].contacts.iter().any(|c| c.impulse_n > 0.0 && matches!(c.key, ContactKey::DiskSegment { .. })));
    for (frame, w) in worlds.iter().enumerate() {
        check_particles(&piece(&vtk.join(format!("particles_{frame:06}.vtp"))), w);
        check_contacts(&piece(&vtk.join(format!("contacts_{frame:06}.vtp"))), w);
    }
    let walls = piece(&vtk.join("walls.vtp"));
    assert_eq!(walls.lines.as_ref().map(|l| l.num_cells()), Some(2), "the removed gate is not drawn");
    assert_eq!(values::<u32>(array(&walls.data.cell, "segment"), 1), [0, 1]);
    let w = &worlds[0];
    assert_eq!(xyz(&walls.points), flat([0, 1].into_iter().flat_map(|s| <[Vec2; 2]>::from(w.segments.world(s, &w.bodies)))));
}

#[test]
fn collections_list_the_frames_and_no_temporary_file_remains() {
    let dir = scratch("vtk_pvd");
    let worlds = write_series(&dir);
    let vtk = dir.join("vtk");
    for series in ["particles", "contacts"] {
        let sets = collection(&vtk.join(format!("{series}.pvd")));
        let files: Vec<_> = sets.iter().map(|s| s.1.clone()).collect();
        assert_eq!(files, [format!("{series}_000000.vtp"), format!("{series}_000001.vtp")]);
        let times: Vec<f64> = sets.iter().map(|s| s.0).collect();
        assert_eq!(times, worlds.iter().map(|w| w.time).collect::<Vec<_>>());
        assert!(times[1] > times[0]);
    }
    let mut listing: Vec<String> =
        std::fs::read_dir(&vtk).expect("listing").map(|e| e.expect("entry").file_name().to_string_lossy().into_owned()).collect();
    listing.sort();
    assert!(listing.iter().all(|f| !f.ends_with(".tmp")), "{listing:?}");
    let expected = [
        "contacts.pvd",
        "contacts_000000.vtp",
        "contacts_000001.vtp",
        "particles.pvd",
        "particles_000000.vtp",
        "particles_000001.vtp",
        "walls.vtp",
    ];
    assert_eq!(listing, expected);
}

/// Reads each file with VTK's reader (`vtk_check::run_pyvtk`): argv = directory, then (file, points,
/// cells) triples; the particles have radii and both collections parse.
const PYVTK_CHECK: &str = r#"
directory, rest = sys.argv[1], sys.argv[2:]
for name, points, cells in zip(rest[0::3], rest[1::3], rest[2::3]):
    out = read(directory, name, int(points), int(cells))
    if name.startswith("particles"):
        assert out.GetPointData().GetArray("radius").GetValue(0) > 0, name
for series in ("particles", "contacts"):
    ET.parse(directory + "/" + series + ".pvd")
"#;

#[test]
fn vtk_own_reader_reads_every_file() {
    if !vtk_check::pyvtk_available() {
        return;
    }
    let dir = scratch("vtk_pyvtk");
    let worlds = write_series(&dir);
    let mut args = vec![dir.join("vtk").display().to_string()];
    let mut file = |name: String, points: usize, cells: usize| args.extend([name, points.to_string(), cells.to_string()]);
    file("walls.vtp".into(), 4, 2);
    for (frame, w) in worlds.iter().enumerate() {
        let active = w.contacts.iter().filter(|c| c.impulse_n > 0.0).count();
        file(format!("particles_{frame:06}.vtp"), w.disks.len(), w.disks.len());
        file(format!("contacts_{frame:06}.vtp"), 2 * active, active);
    }
    vtk_check::run_pyvtk(PYVTK_CHECK, &args);
}
