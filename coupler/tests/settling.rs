//! Coupled physics of single grains in water, run in one process (the same step as the three
//! processes, `coupler::inprocess`): terminal settling velocity against the drag law, no
//! oscillation at large steps, a neutrally buoyant grain at rest, and the momentum the fluid
//! loses equal to what the grains receive.

use coupler::inprocess::{run_in_process, Coupled};
use coupler::scene::CoupledScene;
use fluid::coupling::drag::DragLaw;
use fluid::coupling::forces::fluid_at;
use std::path::{Path, PathBuf};

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// examples/settling_disk.toml with `edits` (pairs of exact text replacements, each present
/// once) and its packing file given by absolute path.
fn settling_scene(edits: &[(&str, &str)]) -> CoupledScene {
    let mut text = std::fs::read_to_string(examples().join("settling_disk.toml")).unwrap();
    let packing = examples().join("settling_disk_packing.json");
    let mut all = vec![("file = \"settling_disk_packing.json\"", format!("file = {:?}", packing.display().to_string()))];
    all.extend(edits.iter().map(|(a, b)| (*a, b.to_string())));
    for (from, to) in all {
        assert_eq!(text.matches(from).count(), 1, "`{from}` must occur once in settling_disk.toml");
        text = text.replacen(from, &to, 1);
    }
    CoupledScene::from_text(&text, "settling_disk.toml (edited)").unwrap()
}

fn scratch(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grainflow-settling-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// What one disk sees after a step: its slip |u_p − u_f(x_p)|; the drag law's terminal slip at
/// the local porosity, the s that solves the force balance γ(s, φ) s = |m g + F_pressure| with
/// the step's pressure force; its buoyancy F_pressure,y / (ρ_f V |g|); its vertical velocity.
struct Sample {
    time: f64,
    slip: f64,
    terminal: f64,
    buoyancy: f64,
    velocity: f64,
}

fn sample(c: &Coupled) -> Sample {
    let f = &c.fluid.as_ref().unwrap().core;
    let d = &c.disks()[0];
    let at = fluid_at(&f.fluid, &f.coupling.locator().locate(d.position).unwrap(), &f.fluid.phi);
    let law = DragLaw { rho: f.fluid.physics.rho, eta: f.fluid.physics.eta, exponent: f.coupling.settings.drag_exponent };
    let (g, m, p) = (f.fluid.physics.gravity, 1.0 / d.inverse_mass, c.forces()[0].pressure);
    let weight = (m * g[0] + p[0]).hypot(m * g[1] + p[1]);
    let slip = (d.velocity[0] - at.velocity[0]).hypot(d.velocity[1] - at.velocity[1]);
    let buoyancy = p[1] / (law.rho * d.volume * g[1].abs());
    Sample { time: c.grains.world.time, slip, terminal: law.terminal_slip(weight, at.porosity, 2.0 * d.radius), buoyancy, velocity: d.velocity[1] }
}

fn settle(scene: &CoupledScene, label: &str) -> Vec<Sample> {
    let out = scratch(label);
    let mut samples = Vec::new();
    run_in_process(scene, &out, |c| samples.push(sample(c))).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    samples
}

#[test]
fn a_settling_disk_reaches_the_drag_laws_terminal_velocity_with_and_without_the_corrector() {
    // The disk relaxes to its terminal slip in m/γ ≈ 0.043 s; after 0.25 s (≈ 6 of them) the
    // transient is below e⁻⁶ ≈ 0.25 %. On the plateau the force balance moves in jumps: ∇p and
    // so the pressure force are constant per triangle and change as the disk crosses an edge
    // (every 0.05 s), and the velocity follows each jump with the same time constant. Averaged
    // over the plateau's crossings the mean slip must equal the mean terminal slip of the drag
    // law within the 2 %.
    for pc in ["true", "false"] {
        let scene = settling_scene(&[("dt = 1e-3", &format!("dt = 1e-3\npredictor_corrector = {pc}"))]);
        let samples = settle(&scene, &format!("pc-{pc}"));
        let plateau: Vec<&Sample> = samples.iter().filter(|s| s.time > 0.25).collect();
        assert!(plateau.len() > 200);
        let mean = |f: &dyn Fn(&Sample) -> f64| plateau.iter().map(|s| f(s)).sum::<f64>() / plateau.len() as f64;
        let (slip, terminal, buoyancy) = (mean(&|s| s.slip), mean(&|s| s.terminal), mean(&|s| s.buoyancy));
        eprintln!("predictor_corrector = {pc}: mean slip {slip:.5} m/s, mean terminal slip {terminal:.5} m/s, buoyancy / (ρ_f V g) = {buoyancy:.4}");
        assert!((slip / terminal - 1.0).abs() < 0.02, "predictor_corrector = {pc}: mean slip {slip} vs terminal slip {terminal}");
    }
}

#[test]
fn the_implicit_drag_does_not_oscillate_at_large_steps() {
    // Δt = 0.05 s exceeds the relaxation time m/γ ≈ 0.043 s: an explicit drag would overshoot
    // the terminal velocity with an amplification 1 − Δt γ/m ≈ −0.16, alternating the sign of
    // the slip's error every step. The implicit (Patankar) drag approaches it from below: the
    // speed never exceeds its final plateau (the mean of the last three steps) by more than 1 %
    // (the plateau's wander as the disk crosses elements, ±1 % at Δt = 1e-3 s too), and once the
    // changes smaller than that wander are left out, they never alternate in sign.
    let scene = settling_scene(&[("dt = 1e-3", "dt = 5e-2"), ("output_interval = 0.01", "output_interval = 0.1")]);
    let samples = settle(&scene, "large-dt");
    assert!(samples.len() >= 10);
    let speeds: Vec<f64> = samples.iter().map(|s| -s.velocity).collect();
    let plateau = speeds[speeds.len() - 3..].iter().sum::<f64>() / 3.0;
    eprintln!("speeds at Δt = 0.05 s: {speeds:.4?}, plateau {plateau:.4}");
    for (s, speed) in samples.iter().zip(&speeds) {
        assert!(*speed < 1.01 * plateau, "t = {}: speed {speed} overshoots the plateau {plateau}", s.time);
    }
    let changes: Vec<f64> = speeds.windows(2).map(|w| w[1] - w[0]).filter(|dv| dv.abs() > 0.01 * plateau).collect();
    assert!(changes.windows(2).all(|w| w[0] * w[1] > 0.0), "the velocity oscillates: changes {changes:?}");
}

#[test]
fn a_grain_of_the_fluids_density_stays_put() {
    // ρ_p = ρ_f: buoyancy −V ∇p = −V ρ_f g balances the weight exactly in a hydrostatic fluid,
    // so the drag never starts. After 0.5 s the disk has moved less than the contact tolerance
    // (1e-6 m); the residual motion is the round-off of the pressure solve (|∇p| ≈ 1e4 Pa/m to
    // ~1e-10 relative gives 1e-6 m/s² at most, 1e-7 m over 0.5 s).
    let scene = settling_scene(&[("grain_density = 1840.0", "grain_density = 1000.0")]);
    let out = scratch("neutral");
    let (_, c) = run_in_process(&scene, &out, |_| {}).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    let d = &c.disks()[0];
    let moved = (d.position[0] - 0.02).hypot(d.position[1] - 0.18);
    assert!(moved < 1e-6, "the neutral disk moved {moved} m");
}

#[test]
fn the_fluid_loses_the_momentum_the_grains_receive() {
    // Every step the fluid's force Σ_i (f_i − β_i u_i) ∫N_i dΩ (explicit density and implicit
    // friction at the end-of-step fluid velocity) equals −Σ_p F_drag,p, the drag the grains
    // advance with, to round-off (1e-12 relative). The pressure part is exchanged inside the
    // fluid's equation (−φ∇p), not through the force. Checked with the predictor–corrector
    // off: with it, the grains advance with α f₀ + (1 − α) f₁ while the fluid keeps the
    // corrector's solve, whose own balance is this one.
    let scene = settling_scene(&[("dt = 1e-3", "dt = 1e-3\npredictor_corrector = false")]);
    let out = scratch("momentum");
    let mut checked = 0;
    run_in_process(&scene, &out, |c| {
        let f = &c.fluid.as_ref().unwrap().core;
        let fl = &f.fluid;
        let on_fluid: Vec<f64> = (0..2)
            .map(|k| (0..fl.mesh.nodes.len()).map(|i| (fl.force[i][k] - fl.friction[i] * fl.velocity(i)[k] / fl.phi[i]) * f.coupling.nodal_area()[i]).sum())
            .collect();
        let on_grains = c.forces().iter().fold([0.0; 2], |s, f| [s[0] + f.drag[0], s[1] + f.drag[1]]);
        for k in 0..2 {
            let scale = on_grains[1].abs().max(1e-30);
            assert!((on_fluid[k] + on_grains[k]).abs() <= 1e-12 * scale, "step {}: fluid {on_fluid:?}, grains {on_grains:?}", c.steps);
        }
        checked += 1;
    })
    .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    assert!(checked > 100);
}
