//! Range checks of `[coupling]` and the cross-checks between `[grains]` and `[flow]`.

use super::schema::CouplingSection;
use super::CoupledSceneError;
use fluid::coupling::drag::DragExponent;
use fluid::scene::Rectangle;
use granular::output::packing::Packing;
use granular::scene::{BoxSection, LoadedScene};
use std::path::Path;

/// Most coupled steps a run may take (as the fluid solver allows).
const MAX_STEPS: f64 = 1e7;

fn check<T: std::fmt::Display>(path: &Path, key: &str, value: T, ok: bool, expected: &str) -> Result<(), CoupledSceneError> {
    if ok {
        Ok(())
    } else {
        Err(CoupledSceneError::invalid(path, key, expected, value))
    }
}

/// Every `[coupling]` key within its range; the first violation is reported.
pub(crate) fn coupling(path: &Path, c: &CouplingSection) -> Result<(), CoupledSceneError> {
    check(path, "coupling.dt", c.dt, c.dt > 0.0 && c.dt.is_finite(), "a finite step (s) > 0")?;
    check(path, "coupling.alpha", c.alpha, (0.0..=1.0).contains(&c.alpha), "a weight in [0, 1]")?;
    check(path, "coupling.volume_scale", c.volume_scale, c.volume_scale > 0.0 && c.volume_scale <= 1.0, "a scale in (0, 1]")?;
    let s = &c.settings;
    check(path, "coupling.min_porosity", s.min_porosity, s.min_porosity > 0.0 && s.min_porosity < 1.0, "a porosity in (0, 1)")?;
    if let DragExponent::Fixed(beta) = s.drag_exponent {
        check(path, "coupling.drag_exponent.fixed", beta, beta >= 0.0 && beta.is_finite(), "a finite exponent >= 0")?;
    }
    check(path, "coupling.output_interval", c.output_interval, c.output_interval >= 0.0 && c.output_interval.is_finite(), "a finite interval (s) >= 0")?;
    check(path, "coupling.startup_timeout", c.startup_timeout, c.startup_timeout > 0.0 && c.startup_timeout.is_finite(), "a finite time (s) > 0")?;
    if let Some(command) = &c.fluid_command {
        let found = format!("{command:?}");
        check(path, "coupling.fluid_command", found, command.first().is_some_and(|p| !p.is_empty()), "a command line [program, arguments…] with a non-empty program")?;
    }
    Ok(())
}

/// At most [`MAX_STEPS`] coupled steps until `grains.time.max_time`.
pub(crate) fn steps(path: &Path, dt: f64, max_time: f64) -> Result<(), CoupledSceneError> {
    let steps = (max_time / dt).ceil();
    check(path, "coupling.dt", dt, steps <= MAX_STEPS, &format!("at most 10⁷ coupled steps (grains.time.max_time / coupling.dt = {steps:e})"))
}

/// `flow.gravity`, when given, equals the grains' gravity.
pub(crate) fn gravity(path: &Path, grains: [f64; 2], flow: Option<[f64; 2]>) -> Result<(), CoupledSceneError> {
    match flow {
        Some(g) if g != grains => Err(CoupledSceneError::invalid(
            path,
            "flow.gravity",
            format!("the grains' gravity grains.gravity = [{}, {}] (or no flow.gravity: it defaults to it)", grains[0], grains[1]),
            format!("[{}, {}]", g[0], g[1]),
        )),
        _ => Ok(()),
    }
}

/// A structured fluid mesh contains the grains' box [0, width] × [0, height], and its cells are
/// no smaller than the largest disk (the unresolved model averages over elements larger than the
/// disks).
pub(crate) fn rectangle(path: &Path, r: &Rectangle, domain: &BoxSection, largest_diameter: f64) -> Result<(), CoupledSceneError> {
    let [x0, y0] = r.origin;
    let (x1, y1) = (x0 + r.width, y0 + r.height);
    let eps = 1e-9 * domain.width.hypot(domain.height);
    let covers = x0 <= eps && y0 <= eps && x1 >= domain.width - eps && y1 >= domain.height - eps;
    let expected = format!("a rectangle containing the grains' box [0, {}] × [0, {}] m (grains.box)", domain.width, domain.height);
    check(path, "flow.mesh.rectangle", format!("[{x0}, {x1}] × [{y0}, {y1}] m"), covers, &expected)?;
    let cell = (r.width / r.nx as f64).min(r.height / r.ny as f64);
    let expected = format!("cells at least as large as the largest disk diameter {largest_diameter} m (the unresolved model averages the fluid over elements larger than the disks)");
    check(path, "flow.mesh.rectangle", format!("a cell size min(width / nx, height / ny) = {cell} m"), cell >= largest_diameter, &expected)
}

/// Diameter of the largest disk of the grains: d (1 + p) for a column, read from the file for a
/// packing.
pub(crate) fn largest_disk_diameter(path: &Path, grains: &LoadedScene) -> Result<f64, CoupledSceneError> {
    let scene = &grains.scene;
    if let Some(column) = &scene.column {
        return Ok(column.disk_diameter * (1.0 + column.polydispersity));
    }
    let source = scene.packing.as_ref().expect("validated: a scene has a column or a packing");
    let file = grains.resolve(&source.file);
    let packing = Packing::read(&file).map_err(|message| CoupledSceneError::Grains { path: path.to_path_buf(), source: granular::scene::SceneError::Packing { path: file, message } })?;
    Ok(packing.grains.iter().flat_map(|g| g.disks.iter().map(|d| 2.0 * d.radius)).fold(0.0, f64::max))
}
