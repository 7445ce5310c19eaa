//! Interaction force between the fluid and one disk (docs/design.md §4.2–4.3), and the drag's share on
//! the fluid as an explicit force density plus an implicit nodal friction.
//!
//! On disk p: F_p = F_drag + F_pressure with F_pressure = −V_p ∇p(x_p) and the implicit
//! (Patankar) drag of [`implicit_drag`], implicit in both the disk's velocity and the fluid's:
//! the fluid step solves with the drag's dependence on its own velocity ([`drag_on_fluid`]), so
//! that a dense packing, where γ is large, is a Darcy resistance the fluid meets within the step
//! instead of a force that lags one step behind and lets the fluid accelerate through the grains.
//!
//! Why the pressure part is not in the reaction: the fluid's momentum equation (docs/design.md §3.1)
//! written with the full −∇p and the reaction f = −Σ(F_drag + F_pressure) is, in the continuum,
//! −φ∇p with the reaction of the drag alone, since −Σ F_pressure per unit volume is (1 − φ)∇p.
//! The fluid takes the second form, implicitly ([`crate::element::Properties::solid_pressure`]): at
//! rest ∇p = ρ_f g exactly for any porosity, and each grain feels −V_p ∇p = −V_p ρ_f g
//! (Archimedes). Carried explicitly in f instead, the pressure part lags a step behind the
//! pressure it balances, and a lone grain in a coarse element sees only part of its buoyancy
//! (the P1 pressure cannot follow a force concentrated on one element's nodes).

use super::drag::DragLaw;
use super::locator::Location;
use super::porosity::Kernel;
use crate::solver::Fluid;
use crate::system::dof;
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
/// ∇N_k = (y_{k+1} − y_{k+2}, x_{k+2} − x_{k+1}) / (2A)), with `phi` the nodal porosity of the
/// fluid's current velocity: φⁿ (`fluid.phi_old`) before a step, whose velocity is still vⁿ, and
/// φⁿ⁺¹ (`fluid.phi`) after it.
pub fn fluid_at(fluid: &Fluid, location: &Location, phi: &[f64]) -> FluidAt {
    let nodes = fluid.mesh.triangles[location.triangle].map(|n| n as usize);
    let corners = nodes.map(|n| fluid.mesh.nodes[n]);
    let twice_area = 2.0 * fluid.mesh.area(location.triangle);
    let l = location.barycentric;
    let mut at = FluidAt { porosity: 0.0, velocity: [0.0; 2], pressure_gradient: [0.0; 2] };
    for k in 0..3 {
        let (n, next, last) = (nodes[k], corners[(k + 1) % 3], corners[(k + 2) % 3]);
        let grad = [(next[1] - last[1]) / twice_area, (last[0] - next[0]) / twice_area];
        let phi = phi[n];
        at.porosity += l[k] * phi;
        for c in 0..2 {
            at.velocity[c] += l[k] * fluid.x[dof(n, c)] / phi;
            at.pressure_gradient[c] += fluid.x[dof(n, 2)] * grad[c];
        }
    }
    at
}

/// The implicit drag of one disk over a coupling step of `dt` (docs/design.md §4.3, Patankar), fixed
/// before the fluid step from the fluid at its start (`at`) and gravity `gravity`:
///   F_drag = −γ_eff (a − u_f⁺),  γ_eff = γ / (1 + Δt γ / m),  a = u + Δt W/m,
/// γ = γ(|u − u_f|, φ, 2r) at the slip at the step's start, u_f⁺ the fluid velocity at the
/// disk after the step (the fluid solves with −γ_eff (u_f⁺ − a) implicitly), and W = m g +
/// F_pressure the load of a free grain. This is F_drag = −γ (u⁺ − u_f⁺) for the velocity
/// u⁺ = u + Δt (W + F_drag)/m the free disk reaches: at a steady slip it gives F_drag = −W, the
/// drag law's terminal slip.
///
/// A grain held by contacts (`contacts` > 0) does not accelerate under W: the contacts'
/// reaction, which the fluid does not know, balances it (W = 0, a = u). Predicting free flight
/// for it would make the drag carry the packing's whole submerged weight and fluidise a resting
/// column. `inverse_mass` = 0 is an immobile disk: γ_eff = γ, a = u.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImplicitDrag {
    pub gamma_eff: f64,
    /// a (m/s).
    pub target: [f64; 2],
}

pub fn implicit_drag(disk: &DiskState, at: &FluidAt, law: &DragLaw, gravity: [f64; 2], dt: f64) -> ImplicitDrag {
    let slip = [disk.velocity[0] - at.velocity[0], disk.velocity[1] - at.velocity[1]];
    // |slip| as √(x² + y²): glibc's hypot, which also guards against overflow no slip comes near,
    // took 1.9 % of the fluid process's time in the coupled bench.
    let gamma = law.gamma((slip[0] * slip[0] + slip[1] * slip[1]).sqrt(), at.porosity, 2.0 * disk.radius);
    let m_inv = disk.inverse_mass;
    if m_inv == 0.0 {
        return ImplicitDrag { gamma_eff: gamma, target: disk.velocity };
    }
    let free = if disk.contacts == 0 { dt } else { 0.0 };
    let pressure = at.pressure_gradient.map(|g| -disk.volume * g);
    let target = std::array::from_fn(|c| disk.velocity[c] + free * (gravity[c] + pressure[c] * m_inv));
    ImplicitDrag { gamma_eff: gamma / (1.0 + dt * gamma * m_inv), target }
}

/// The drags' explicit force density and implicit friction on the fluid, per node:
///   f_i = Σ_p w_pi γ_eff,p a_p / ∫N_i,  β_i = Σ_p w_pi γ_eff,p / ∫N_i,
/// so that the fluid's force at node i is f_i − β_i u_i, with the porosity's weights w_pi.
/// With the drag evaluated on u_f⁺(x_p) = Σ_i w_pi u_i, Σ_i (f_i − β_i u_i) ∫N_i = −Σ_p F_drag,p
/// exactly: the momentum the disks receive, the fluid loses.
pub fn drag_on_fluid(kernel: &Kernel, drags: &[ImplicitDrag], nodal_area: &[f64], density: &mut [[f64; 2]], friction: &mut [f64]) {
    density.fill([0.0; 2]);
    friction.fill(0.0);
    for (p, d) in drags.iter().enumerate() {
        for &(node, w) in kernel.weights(p) {
            let n = node as usize;
            friction[n] += w * d.gamma_eff;
            for c in 0..2 {
                density[n][c] += w * d.gamma_eff * d.target[c];
            }
        }
    }
    for ((f, b), &area) in density.iter_mut().zip(friction.iter_mut()).zip(nodal_area) {
        *f = f.map(|v| v / area);
        *b /= area;
    }
}

/// The fluid velocity a disk's drag sees after the step, u_f⁺ = Σ_i w_pi v_i/φ_i.
pub fn kernel_velocity(fluid: &Fluid, weights: &[(u32, f64)]) -> [f64; 2] {
    weights.iter().fold([0.0; 2], |u, &(node, w)| {
        let (n, phi) = (node as usize, fluid.phi[node as usize]);
        [u[0] + w * fluid.x[dof(n, 0)] / phi, u[1] + w * fluid.x[dof(n, 1)] / phi]
    })
}
