//! The fluid side of the coupling: porosity from disks (both methods), forces on the disks and
//! their reaction on the fluid, the implicit drag's terminal velocity, hydrostatics with grains,
//! and the solver's state snapshot.

use fluid::boundary::{BoundaryCondition, Condition};
use fluid::coupling::drag::{DragExponent, DragLaw};
use fluid::coupling::overlap::disk_triangle_area;
use fluid::coupling::porosity::{check_sizes, PorosityMethod, SizeCheck};
use fluid::coupling::{Coupling, CouplingError, CouplingSettings};
use fluid::element::Properties;
use fluid::mesh::{rectangle, Mesh};
use fluid::solver::{Fluid, NewtonSettings};
use fluid::system::dof;
use schemas::protocol::{DiskForce, DiskState};
use std::f64::consts::PI;

const RHO: f64 = 1000.0;
const ETA: f64 = 1e-3;
const G: [f64; 2] = [0.0, -9.81];

/// Deterministic uniform numbers in [0, 1) (SplitMix64).
struct Random(u64);

impl Random {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / 2f64.powi(64)
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// A disk of radius `r` whose fluid volume is `scale` π r² and whose mass is `density` × that
/// volume, at rest.
fn disk(position: [f64; 2], r: f64, density: f64, scale: f64) -> DiskState {
    let volume = scale * PI * r * r;
    DiskState { position, radius: r, volume, inverse_mass: 1.0 / (density * volume), grain_position: position, ..Default::default() }
}

/// The unit square on n × n cells with its interior nodes jittered by up to a quarter cell.
fn jittered_square(n: usize, random: &mut Random) -> Mesh {
    let mut mesh = rectangle([0.0, 0.0], 1.0, 1.0, n, n);
    for (k, p) in mesh.nodes.iter_mut().enumerate() {
        let (i, j) = (k % (n + 1), k / (n + 1));
        if i > 0 && i < n && j > 0 && j < n {
            p[0] += random.range(-0.25, 0.25) / n as f64;
            p[1] += random.range(-0.25, 0.25) / n as f64;
        }
    }
    mesh
}

/// Disks of radius up to `r_max` at random points, and centred on nodes, on edge midpoints and
/// just inside the walls (poking out of the mesh).
fn test_disks(mesh: &Mesh, random: &mut Random, r_max: f64, scale: f64) -> Vec<DiskState> {
    let mut disks: Vec<DiskState> = (0..150).map(|_| disk([random.range(0.0, 1.0), random.range(0.0, 1.0)], random.range(0.2, 1.0) * r_max, 2500.0, scale)).collect();
    for k in (0..mesh.nodes.len()).step_by(7) {
        disks.push(disk(mesh.nodes[k], random.range(0.2, 1.0) * r_max, 2500.0, scale));
    }
    for t in mesh.triangles.iter().step_by(11) {
        let (a, b) = (mesh.nodes[t[0] as usize], mesh.nodes[t[1] as usize]);
        disks.push(disk([0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])], random.range(0.2, 1.0) * r_max, 2500.0, scale));
    }
    disks.push(disk([0.3, 0.5 * r_max], r_max, 2500.0, scale));
    disks.push(disk([1.0 - 0.1 * r_max, 0.7], r_max, 2500.0, scale));
    disks
}

/// A water-filled closed unit box on n × n cells, no-slip walls, Δt = 1 ms.
fn water_box(mesh: Mesh) -> Fluid {
    let bcs: Vec<BoundaryCondition> = (0..4).map(|b| BoundaryCondition { boundary: b, condition: Condition::Velocity([0.0, 0.0]) }).collect();
    let physics = Properties { rho: RHO, eta: ETA, gravity: G, advection: true, solid_pressure: true };
    Fluid::initialize(mesh, physics, NewtonSettings { max_iterations: 10, tolerance: 1e-10, absolute: 1e-9, reuse: None }, &bcs).unwrap()
}

/// p = ρ g · (x − x₀): hydrostatic, zero at node 0 (the pinned node of a closed box).
fn set_hydrostatic(fluid: &mut Fluid) {
    let x0 = fluid.mesh.nodes[0];
    for (n, x) in fluid.mesh.nodes.iter().enumerate() {
        fluid.x[dof(n, 2)] = RHO * (G[0] * (x[0] - x0[0]) + G[1] * (x[1] - x0[1]));
    }
}

fn settings(porosity: PorosityMethod, min_porosity: f64) -> CouplingSettings {
    CouplingSettings { porosity, min_porosity, ..Default::default() }
}

#[test]
fn both_porosity_methods_conserve_the_solid_volume() {
    // Σ_i (1 − φ_i) ∫N_i = Σ_p V_p. Each node's 1 − (1 − s_i/a_i) costs an absolute round-off of
    // ~ε a_i, so the sum is exact to ~ε |Ω|: demand 1e-13 (|Ω| = 1 m²).
    let mut random = Random(7);
    let mesh = jittered_square(12, &mut random);
    for scale in [1.0, 0.75] {
        let disks = test_disks(&mesh, &mut random, 0.03, scale);
        let volume: f64 = disks.iter().map(|d| d.volume).sum();
        for method in [PorosityMethod::Lumped, PorosityMethod::Exact] {
            // φ_min far below any porosity reached: nothing clamped.
            let mut coupling = Coupling::new(&mesh, settings(method, -1e9));
            let mut phi = vec![0.0; mesh.nodes.len()];
            let report = coupling.porosity(&mesh, &disks, &mut phi).unwrap();
            let seen: f64 = phi.iter().zip(coupling.nodal_area()).map(|(p, a)| (1.0 - p) * a).sum();
            assert!((seen - volume).abs() < 1e-13, "{method:?}, scale {scale}: {seen} vs {volume}");
            assert!((report.solid_volume - volume).abs() < 1e-13 && report.disk_volume == volume);
            assert_eq!(report.clamped_nodes, 0);
            assert!(phi.iter().all(|&p| p <= 1.0));
        }
    }
}

#[test]
fn the_clamp_reports_what_it_removed() {
    let mut random = Random(11);
    let mesh = jittered_square(8, &mut random);
    // Large overlapping disks: some nodes reach φ < 0.2.
    let disks: Vec<DiskState> = (0..60).map(|_| disk([random.range(0.3, 0.5), random.range(0.3, 0.5)], 0.04, 2500.0, 1.0)).collect();
    for method in [PorosityMethod::Lumped, PorosityMethod::Exact] {
        let mut coupling = Coupling::new(&mesh, settings(method, 0.2));
        let mut phi = vec![0.0; mesh.nodes.len()];
        let report = coupling.porosity(&mesh, &disks, &mut phi).unwrap();
        assert!(report.clamped_nodes > 0 && report.min_porosity < 0.2);
        assert!(phi.iter().all(|&p| (0.2..=1.0).contains(&p)));
        let seen: f64 = phi.iter().zip(coupling.nodal_area()).map(|(p, a)| (1.0 - p) * a).sum();
        assert!((seen - report.clamped_solid_volume).abs() < 1e-14);
        assert!((report.solid_volume - report.disk_volume).abs() < 1e-13);
        assert!(report.removed_by_clamp() > 0.0);
        assert_eq!(phi.iter().filter(|&&p| p == 0.2).count(), report.clamped_nodes);
    }
}

#[test]
fn exact_overlaps_of_a_disk_tile_its_area() {
    // Over all triangles of the mesh, the clipped areas of a disk inside it add up to π r² (a sum
    // of tens of terms of size ≤ π r²: 1e-14 relative), wherever the disk sits.
    let mut random = Random(3);
    let mesh = jittered_square(10, &mut random);
    for _ in 0..200 {
        let r = random.range(0.005, 0.15);
        let c = [random.range(r, 1.0 - r), random.range(r, 1.0 - r)];
        let total: f64 = mesh.triangles.iter().map(|t| disk_triangle_area(c, r, t.map(|n| mesh.nodes[n as usize]))).sum();
        assert!((total / (PI * r * r) - 1.0).abs() < 1e-14, "c {c:?}, r {r}: {total}");
    }
}

#[test]
fn lumped_and_exact_agree_for_a_disk_deep_inside_one_triangle() {
    // The exact method puts a third of the volume on each node of the triangle; the lumped
    // method N_i(x_p): equal at the centroid.
    let mesh = rectangle([0.0, 0.0], 1.0, 1.0, 4, 4);
    let t = mesh.triangles[5].map(|n| mesh.nodes[n as usize]);
    let centroid = [(t[0][0] + t[1][0] + t[2][0]) / 3.0, (t[0][1] + t[1][1] + t[2][1]) / 3.0];
    let disks = [disk(centroid, 0.01, 2500.0, 1.0)];
    let mut phis = Vec::new();
    for method in [PorosityMethod::Lumped, PorosityMethod::Exact] {
        let mut phi = vec![0.0; mesh.nodes.len()];
        Coupling::new(&mesh, settings(method, 0.2)).porosity(&mesh, &disks, &mut phi).unwrap();
        phis.push(phi);
    }
    assert!(phis[0].iter().zip(&phis[1]).all(|(a, b)| (a - b).abs() < 1e-14));
}

#[test]
fn size_check_compares_elements_with_disks() {
    let mesh = rectangle([0.0, 0.0], 1.0, 1.0, 10, 10);
    let h = 2.0 * (0.005 / PI).sqrt();
    match check_sizes(&mesh, &[disk([0.5, 0.5], 0.01, 2500.0, 1.0)]) {
        SizeCheck::Coarser { smallest_element, largest_disk } => assert!((smallest_element - h).abs() < 1e-15 && largest_disk == 0.02),
        other => panic!("{other:?}"),
    }
    assert!(matches!(check_sizes(&mesh, &[disk([0.5, 0.5], 0.01, 2500.0, 1.0), disk([0.5, 0.5], 0.05, 2500.0, 1.0)]), SizeCheck::Finer { .. }));
}

/// A fluid in motion with a varying porosity: v, p and φ random.
fn stirred_fluid(random: &mut Random) -> Fluid {
    let mut fluid = water_box(jittered_square(10, random));
    for v in fluid.x.iter_mut() {
        *v = random.range(-1.0, 1.0);
    }
    let phi: Vec<f64> = (0..fluid.mesh.nodes.len()).map(|_| random.range(0.4, 1.0)).collect();
    fluid.set_initial_porosity(&phi).unwrap();
    fluid
}

/// The implicit drag prepared from the fluid as it is, and the forces on the disks with it (no
/// fluid step between: u_f⁺ is the current fluid velocity).
fn drag_and_forces(coupling: &mut Coupling, fluid: &mut Fluid, disks: &[DiskState], dt: f64, forces: &mut [DiskForce]) -> Result<fluid::coupling::ForceReport, CouplingError> {
    coupling.prepare_drag(fluid, disks, dt)?;
    coupling.forces_on(fluid, disks, forces)
}

#[test]
fn the_fluid_receives_exactly_minus_the_drag_on_the_disks() {
    // The fluid's force Σ_i (f_i − β_i u_i) ∫N_i (explicit density and implicit friction, lumped)
    // against −Σ_p F_drag,p: a sum of ~300 terms, each exact to ~ε: 1e-13 relative to Σ|F_drag|.
    // The pressure part is the fluid's own −φ∇p, not exchanged.
    let mut random = Random(5);
    let mut fluid = stirred_fluid(&mut random);
    let mut disks = test_disks(&fluid.mesh, &mut random, 0.03, 0.8);
    for d in &mut disks {
        d.velocity = [random.range(-0.5, 0.5), random.range(-0.5, 0.5)];
    }
    for method in [PorosityMethod::Lumped, PorosityMethod::Exact] {
        let mut coupling = Coupling::new(&fluid.mesh, settings(method, 0.2));
        let mut forces = vec![DiskForce::default(); disks.len()];
        let report = drag_and_forces(&mut coupling, &mut fluid, &disks, 1e-3, &mut forces).unwrap();
        let area = coupling.nodal_area();
        let n = fluid.mesh.nodes.len();
        let on_fluid: Vec<f64> = (0..2).map(|c| (0..n).map(|i| (fluid.force[i][c] - fluid.friction[i] * fluid.velocity(i)[c] / fluid.phi[i]) * area[i]).sum()).collect();
        let scale: f64 = forces.iter().map(|f| f.drag[0].abs() + f.drag[1].abs()).sum();
        for c in 0..2 {
            let on_disks: f64 = forces.iter().map(|f| f.drag[c]).sum();
            assert!((on_fluid[c] + on_disks).abs() <= 1e-13 * scale, "{method:?}: {} vs {}", on_fluid[c], on_disks);
            assert!((report.drag[c] - on_disks).abs() <= 1e-13 * scale);
        }
        assert!(report.max_reynolds > 0.0);
    }
}

#[test]
fn a_grain_of_the_fluids_density_neither_rises_nor_sinks() {
    // In a hydrostatic fluid, ∇p = ρ_f g exactly on every triangle (p is linear), so the pressure
    // force −V ∇p cancels the weight ρ_f V g to round-off (1e-13 of ρ_f V |g|), the predicted
    // slip is zero and so is the drag.
    let mut random = Random(9);
    let mut fluid = water_box(jittered_square(10, &mut random));
    set_hydrostatic(&mut fluid);
    let disks: Vec<DiskState> = (0..50).map(|_| disk([random.range(0.05, 0.95), random.range(0.05, 0.95)], 0.02, RHO, random.range(0.7, 1.0))).collect();
    for method in [PorosityMethod::Lumped, PorosityMethod::Exact] {
        let mut coupling = Coupling::new(&fluid.mesh, settings(method, 0.2));
        let mut forces = vec![DiskForce::default(); disks.len()];
        let mut phi = vec![1.0; fluid.mesh.nodes.len()];
        coupling.porosity(&fluid.mesh, &disks, &mut phi).unwrap();
        fluid.set_porosity(&phi).unwrap();
        drag_and_forces(&mut coupling, &mut fluid, &disks, 1e-2, &mut forces).unwrap();
        for (d, f) in disks.iter().zip(&forces) {
            let weight = [G[0] / d.inverse_mass, G[1] / d.inverse_mass];
            let scale = RHO * d.volume * 9.81;
            for c in 0..2 {
                assert!((weight[c] + f.pressure[c]).abs() < 1e-13 * scale);
                assert!(f.drag[c].abs() < 1e-13 * scale);
            }
        }
    }
}

#[test]
fn a_fluid_at_rest_around_resting_grains_stays_hydrostatic() {
    // Neutral grains and immobile heavy ones, at rest in a hydrostatic fluid: no drag, and the
    // fluid's −φ∇p + φρ_f g vanishes for the linear hydrostatic pressure at every point, so one
    // coupled step leaves the fluid at rest (|v| at the round-off of residuals ~1e-12 N/m over a
    // Jacobian ~ρ A/Δt: 1e-12 m/s) and the pressure hydrostatic (1e-9 relative).
    let mut random = Random(13);
    for method in [PorosityMethod::Lumped, PorosityMethod::Exact] {
        let mut fluid = water_box(jittered_square(10, &mut random));
        set_hydrostatic(&mut fluid);
        let hydrostatic = fluid.x.clone();
        let mut disks: Vec<DiskState> = (0..40).map(|_| disk([random.range(0.05, 0.95), random.range(0.05, 0.95)], 0.02, RHO, 0.8)).collect();
        for d in disks.iter_mut().step_by(3) {
            d.inverse_mass = 0.0;
        }
        let mut coupling = Coupling::new(&fluid.mesh, settings(method, 0.2));
        let mut phi = vec![0.0; fluid.mesh.nodes.len()];
        let report = coupling.porosity(&fluid.mesh, &disks, &mut phi).unwrap();
        assert_eq!(report.clamped_nodes, 0);
        fluid.set_initial_porosity(&phi).unwrap();
        let mut forces = vec![DiskForce::default(); disks.len()];
        coupling.prepare_drag(&mut fluid, &disks, 1e-3).unwrap();
        assert!(fluid.advance(1e-3).unwrap().converged);
        coupling.forces_on(&fluid, &disks, &mut forces).unwrap();
        let speed = (0..fluid.mesh.nodes.len()).map(|n| fluid.velocity(n)[0].hypot(fluid.velocity(n)[1])).fold(0.0, f64::max);
        assert!(speed < 1e-12, "{method:?}: |v| = {speed}");
        let p_scale = RHO * 9.81;
        for n in 0..fluid.mesh.nodes.len() {
            assert!((fluid.pressure(n) - hydrostatic[dof(n, 2)]).abs() < 1e-9 * p_scale);
        }
    }
}

#[test]
fn implicit_drag_settles_at_the_drag_laws_terminal_velocity() {
    // Sand (2500 kg/m³, d = 2 mm, volume scale 0.8) in still water of porosity 0.8. The terminal
    // slip u_t solves (ρ_p − ρ_f) V |g| = γ(u_t) u_t (to 1e-12). (1) A disk moving at −u_t is in
    // equilibrium: m g + F_pressure + F_drag = 0 to 1e-10 of its weight (u_t to 1e-12 times
    // d(γu)/du ≤ 2γ, and round-off). (2) From rest, u⁺ = u + Δt (m g + F)/m converges to u_t for
    // small and large Δt: 1e-10 relative after 1 s or 400 steps, whichever is longer. The
    // relaxation time m/γ is ≈ 0.03 s here, so 1 s is > 30 of them (e⁻³⁰ ≈ 1e-13), and at large
    // Δt the implicit update contracts by a factor 1/(1 + Δt γ/m) per step.
    let mut fluid = water_box(rectangle([0.0, 0.0], 1.0, 1.0, 8, 8));
    set_hydrostatic(&mut fluid);
    let phi = 0.8;
    fluid.set_initial_porosity(&vec![phi; fluid.mesh.nodes.len()]).unwrap();
    for exponent in [DragExponent::DiFelice, DragExponent::Fixed(1.8)] {
        let mut coupling = Coupling::new(&fluid.mesh, CouplingSettings { drag_exponent: exponent, ..Default::default() });
        let mut sand = disk([0.4, 0.6], 1e-3, 2500.0, 0.8);
        let law = DragLaw { rho: RHO, eta: ETA, exponent };
        let weight = (2500.0 - RHO) * sand.volume * 9.81;
        let u_t = law.terminal_slip(weight, phi, 2e-3);
        let mut force = [DiskForce::default()];
        sand.velocity = [0.0, -u_t];
        drag_and_forces(&mut coupling, &mut fluid, &[sand], 1e-3, &mut force).unwrap();
        let m = 1.0 / sand.inverse_mass;
        let net = m * G[1] + force[0].pressure[1] + force[0].drag[1];
        assert!(net.abs() < 1e-10 * m * 9.81, "{exponent:?}: net {net}");
        assert!(force[0].drag[0].abs() < 1e-15 && force[0].pressure[0].abs() < 1e-12 * m * 9.81);
        for dt in [1e-4, 1e-2, 1.0] {
            sand.velocity = [0.0, 0.0];
            for _ in 0..400.max((1.0 / dt) as usize) {
                drag_and_forces(&mut coupling, &mut fluid, &[sand], dt, &mut force).unwrap();
                sand.velocity[1] += dt * sand.inverse_mass * (m * G[1] + force[0].pressure[1] + force[0].drag[1]);
            }
            assert!((-sand.velocity[1] / u_t - 1.0).abs() < 1e-10, "{exponent:?}, Δt {dt}: {} vs {u_t}", -sand.velocity[1]);
        }
    }
}

#[test]
fn bad_disks_are_named() {
    let mut fluid = water_box(rectangle([0.0, 0.0], 1.0, 1.0, 4, 4));
    let mut coupling = Coupling::new(&fluid.mesh, CouplingSettings::default());
    let good = disk([0.5, 0.5], 0.01, 2500.0, 1.0);
    let outside = disk([1.5, 0.5], 0.01, 2500.0, 1.0);
    let mut phi = vec![1.0; fluid.mesh.nodes.len()];
    let err = coupling.porosity(&fluid.mesh, &[good, outside], &mut phi).unwrap_err();
    assert!(matches!(err, CouplingError::Outside { disk: 1, .. }), "{err}");
    assert!(err.to_string().contains("disk 1") && err.to_string().contains("(1.5, 0.5)"), "{err}");
    let mut broken = good;
    broken.volume = -1.0;
    let err = coupling.porosity(&fluid.mesh, &[good, good, broken], &mut phi).unwrap_err();
    assert!(err.to_string().starts_with("disk 2: volume is -1"), "{err}");
    broken = good;
    broken.velocity[1] = f64::NAN;
    let mut forces = [DiskForce::default()];
    assert!(matches!(drag_and_forces(&mut coupling, &mut fluid, &[broken], 1e-3, &mut forces), Err(CouplingError::Invalid { disk: 0, field: "velocity y", .. })));
    broken = good;
    broken.inverse_mass = -2.0;
    assert!(matches!(drag_and_forces(&mut coupling, &mut fluid, &[broken], 1e-3, &mut forces), Err(CouplingError::Invalid { field: "inverse mass", .. })));
    assert!(matches!(drag_and_forces(&mut coupling, &mut fluid, &[good, good], 1e-3, &mut forces), Err(CouplingError::Count { disks: 2, forces: 1 })));
}

#[test]
fn settings_read_from_toml_with_defaults() {
    let s: CouplingSettings = toml::from_str("").unwrap();
    assert_eq!(s, CouplingSettings::default());
    assert_eq!((s.porosity, s.min_porosity, s.drag_exponent), (PorosityMethod::Lumped, 0.2, DragExponent::DiFelice));
    let s: CouplingSettings = toml::from_str("porosity = \"exact\"\nmin_porosity = 0.3\ndrag_exponent = { fixed = 1.8 }").unwrap();
    assert_eq!((s.porosity, s.min_porosity, s.drag_exponent), (PorosityMethod::Exact, 0.3, DragExponent::Fixed(1.8)));
    assert!(toml::from_str::<CouplingSettings>("porosty = \"exact\"").is_err());
}

#[test]
fn a_restored_state_replays_the_same_steps() {
    // A lid-driven closed box (its pinned pressure target moves every step), porosity changing:
    // steps after restore() are bit-for-bit the steps after state().
    let mesh = rectangle([0.0, 0.0], 1.0, 1.0, 6, 6);
    let mut bcs: Vec<BoundaryCondition> = (0..3).map(|b| BoundaryCondition { boundary: b, condition: Condition::Velocity([0.0, 0.0]) }).collect();
    bcs.push(BoundaryCondition { boundary: 3, condition: Condition::Velocity([1.0, 0.0]) });
    let physics = Properties { rho: 1.0, eta: 0.01, gravity: G, advection: true, solid_pressure: true };
    let mut fluid = Fluid::initialize(mesh, physics, NewtonSettings { max_iterations: 2, tolerance: 1e-12, absolute: 1e-14, reuse: None }, &bcs).unwrap();
    let n = fluid.mesh.nodes.len();
    let porosity = |k: usize| (0..n).map(|i| 1.0 - 0.05 * ((i + k) % 5) as f64).collect::<Vec<f64>>();
    fluid.advance(0.05).unwrap();
    let saved = fluid.state();
    let run = |fluid: &mut Fluid| {
        for k in 0..3 {
            fluid.set_porosity(&porosity(k)).unwrap();
            fluid.force[k] = [k as f64, 1.0];
            fluid.advance(0.05).unwrap();
        }
        fluid.state()
    };
    let first = run(&mut fluid);
    fluid.restore(&saved);
    assert_eq!(fluid.state(), saved);
    let second = run(&mut fluid);
    assert_eq!(first, second);
    assert_ne!(first, saved);
}
