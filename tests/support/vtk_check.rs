//! Reading back the VTK files a test wrote: with vtkio, and with VTK's own XML readers (Python
//! `vtk`). Shared by the granular and fluid tests, which include this file by path: the solver
//! crates cannot depend on a test crate.

use std::path::Path;
use std::process::Command;
use vtkio::model::Piece;

/// The one inline piece of the data set `pieces` read from `path` by vtkio.
pub fn inline_piece<P>(path: &Path, mut pieces: Vec<Piece<P>>) -> P {
    assert_eq!(pieces.len(), 1, "{}: pieces", path.display());
    match pieces.remove(0) {
        Piece::Inline(p) => *p,
        _ => panic!("{}: piece not inline", path.display()),
    }
}

/// Python defining `read(directory, name, points, cells)`: the data set of the VTK XML file
/// `directory/name` (`.vtu`: UnstructuredGrid, `.vtp`: PolyData) as VTK's reader reads it,
/// failing on any error or warning the reader reports or on other point or cell counts.
const READ: &str = r#"
import sys, vtk, xml.etree.ElementTree as ET

def read(directory, name, points, cells):
    reader = vtk.vtkXMLUnstructuredGridReader() if name.endswith(".vtu") else vtk.vtkXMLPolyDataReader()
    events = []
    for event in ("ErrorEvent", "WarningEvent"):
        reader.AddObserver(event, lambda obj, ev: events.append(ev))
    reader.SetFileName(directory + "/" + name)
    reader.Update()
    out = reader.GetOutput()
    assert reader.GetErrorCode() == 0 and not events, (name, reader.GetErrorCode(), events)
    assert out.GetNumberOfPoints() == points, (name, out.GetNumberOfPoints(), points)
    assert out.GetNumberOfCells() == cells, (name, out.GetNumberOfCells(), cells)
    return out
"#;

/// Whether Python `vtk` can be imported. Without it the test fails with the command that installs
/// it, unless `GRAINFLOW_SKIP_PYVTK=1` skips the check (then `false`, after saying so).
pub fn pyvtk_available() -> bool {
    if Command::new("python3").args(["-c", "import vtk"]).output().is_ok_and(|o| o.status.success()) {
        return true;
    }
    assert!(
        std::env::var("GRAINFLOW_SKIP_PYVTK").is_ok_and(|v| v == "1"),
        "Python `vtk` is not importable: run `python3 -m pip install vtk` (or set GRAINFLOW_SKIP_PYVTK=1 to skip this check)"
    );
    eprintln!("GRAINFLOW_SKIP_PYVTK=1: VTK's own reader not checked");
    false
}

/// Runs the Python `check` (which may call `read`) with `args` as `sys.argv[1:]`; fails the test
/// on any failure, with what Python printed.
pub fn run_pyvtk(check: &str, args: &[String]) {
    let script = format!("{READ}{check}\nprint(\"pyvtk\", vtk.vtkVersion.GetVTKVersion(), \"ok\")\n");
    let out = Command::new("python3").arg("-c").arg(script).args(args).output().expect("python3 runs");
    let report = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "VTK's reader: {report}");
    eprintln!("{}", report.trim());
}
