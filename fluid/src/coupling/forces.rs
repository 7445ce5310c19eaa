//! Interaction force between the fluid and one disk (DESIGN.md §4), and its reaction on the
//! fluid as a nodal force density.
//!
//! On disk p: F_p = F_drag + F_pressure with F_pressure = −V_p ∇p(x_p) and the implicit
//! (Patankar) drag F_drag = −γ_eff (u⁺ − u_f) of [`disk_force`]. On the fluid: −F_p, spread with
//! the porosity's kernel ([`reaction_density`]).
//!
//! Why the pressure part is not in the reaction: the fluid's momentum equation (DESIGN.md eq. 2)
//! written with the full −∇p and the reaction f = −Σ(F_drag + F_pressure) is, in the continuum,
//! −φ∇p with the reaction of the drag alone, since −Σ F_pressure per unit volume is (1 − φ)∇p.
//! The fluid takes the second form, implicitly ([`crate::element::Physics::solid_pressure`]): at
//! rest ∇p = ρ_f g exactly for any porosity, and each grain feels −V_p ∇p = −V_p ρ_f g
//! (Archimedes). Carried explicitly in f instead, the pressure part lags a step behind the
//! pressure it balances, and a lone grain in a coarse element sees only part of its buoyancy
//! (the P1 pressure cannot follow a force concentrated on one element's nodes).

use super::drag::DragLaw;
use super::locator::Location;
use super::porosity::Kernel;
use crate::solver::Fluid;
use crate::system::dof;
use schemas::protocol::DiskForce;
use schemas::protocol::DiskState;

/// The fluid interpolated at a disk's centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FluidAt {
    /// φ(x_p) = Σ_k N_k φ_k.
    pub porosity: f64,
    /// Interstitial velocity u_f = Σ_k N_k v_k / φ_k (m/s), the P1 field of nodal v/φ as in
    /// [`crate::element`].
    pub velocity: [f64; 2],
    /// ∇p = Σ_k p_k ∇N_k, constant on the triangle (Pa/m).
    pub pressure_gradient: [f64; 2],
}

/// Samples `fluid` at `location` (P1 interpolation and gradient on the containing triangle;
/// ∇N_k = (y_{k+1} − y_{k+2}, x_{k+2} − x_{k+1}) / (2A)).
pub fn fluid_at(fluid: &Fluid, location: &Location) -> FluidAt {
    let nodes = fluid.mesh.triangles[location.triangle].map(|n| n as usize);
    let corners = nodes.map(|n| fluid.mesh.nodes[n]);
    let twice_area = 2.0 * fluid.mesh.area(location.triangle);
    let l = location.barycentric;
    let mut at = FluidAt { porosity: 0.0, velocity: [0.0; 2], pressure_gradient: [0.0; 2] };
    for k in 0..3 {
        let (n, next, last) = (nodes[k], corners[(k + 1) % 3], corners[(k + 2) % 3]);
        let grad = [(next[1] - last[1]) / twice_area, (last[0] - next[0]) / twice_area];
        let phi = fluid.phi[n];
        at.porosity += l[k] * phi;
        for c in 0..2 {
            at.velocity[c] += l[k] * fluid.x[dof(n, c)] / phi;
            at.pressure_gradient[c] += fluid.x[dof(n, 2)] * grad[c];
        }
    }
    at
}

/// Force of the fluid on `disk` over a coupling step `dt` (forces held constant over it), with
/// gravity `gravity` (m/s²) and the drag `law`:
///   F_pressure = −V_p ∇p,
///   F_drag = −γ_eff [(u − u_f) + Δt W/m],  γ_eff = γ / (1 + Δt γ / m),
///   W = m g + F_pressure + F_contact,
/// with γ = γ(|u − u_f|, φ, 2r) at the current slip and m = 1 / `inverse_mass`. This is
/// F_drag = −γ (u⁺ − u_f) for the velocity u⁺ = u + Δt (W + F_drag)/m the free particle reaches
/// at the end of the step (Patankar: the drag implicit in the particle velocity). At a steady
/// slip (u⁺ = u) it gives F_drag = −W: the terminal slip is exactly the drag law's.
/// The contact force of the last step is part of the load W: a grain resting in a packing is not
/// predicted to accelerate (W ≈ 0, so F_drag ≈ −γ_eff (u − u_f)), whereas leaving it out would
/// make the drag carry the whole packing's submerged weight (F_drag → −m g − F_pressure as
/// Δt γ/m grows) and fluidise it. `inverse_mass` = 0 is an immobile disk (u⁺ = u):
/// F_drag = −γ (u − u_f).
pub fn disk_force(disk: &DiskState, fluid: &FluidAt, law: &DragLaw, gravity: [f64; 2], dt: f64) -> DiskForce {
    let pressure = fluid.pressure_gradient.map(|g| -disk.volume * g);
    let slip = [disk.velocity[0] - fluid.velocity[0], disk.velocity[1] - fluid.velocity[1]];
    let gamma = law.gamma(slip[0].hypot(slip[1]), fluid.porosity, 2.0 * disk.radius);
    let inverse_mass = disk.inverse_mass;
    let drag = if inverse_mass > 0.0 {
        let gamma_eff = gamma / (1.0 + dt * gamma * inverse_mass);
        std::array::from_fn(|c| -gamma_eff * (slip[c] + dt * (gravity[c] + (pressure[c] + disk.contact_force[c]) * inverse_mass)))
    } else {
        slip.map(|s| -gamma * s)
    };
    DiskForce { drag, pressure }
}

/// The reaction of the disks' drag on the fluid as a nodal force density (N/m³, per unit depth
/// N/m over m²): f_i = −Σ_p w_pi F_drag,p / ∫N_i dΩ, with the porosity's weights w_pi. For the P1
/// field f, ∫ f dΩ = Σ_i f_i ∫N_i dΩ = −Σ_p F_drag,p (Σ_i w_pi = 1): the drag momentum the disks
/// receive, the fluid loses (the pressure part is the fluid's own −φ∇p, see the module).
pub fn reaction_density(kernel: &Kernel, forces: &[DiskForce], nodal_area: &[f64], density: &mut [[f64; 2]]) {
    density.fill([0.0; 2]);
    for (p, force) in forces.iter().enumerate() {
        for &(node, w) in kernel.weights(p) {
            for c in 0..2 {
                density[node as usize][c] -= w * force.drag[c];
            }
        }
    }
    for (f, &area) in density.iter_mut().zip(nodal_area) {
        *f = f.map(|v| v / area);
    }
}
