//! Element residual of the stabilised P1–P1 volume-averaged Navier–Stokes equations
//! (docs/design.md §3.1–3.2; Coppin et al. 2022 eqs. 1–2), written once over [`Scalar`]: on dual numbers
//! its derivatives give the exact element Jacobian, on `f64` it is the residual alone.
//!
//! Unknowns per node: superficial velocity v = φ u (m/s) and pressure p (Pa). With u = v/φ the
//! interstitial velocity (interpolated from nodal v_i/φ_i), the residuals are, for test functions
//! (w, q) and backward Euler in time:
//!   R_w = ∫ w·ρ(v − vⁿ)/Δt + ∫ w·ρ ∇·(v ⊗ u) + ∫ 2ηφ d(u) : ∇w − ∫ p ∇·w − ∫ w·(f + φρg)
//!         + ∫_Γopen w·(p₀ n − ηφ (∇u)ᵀn − β ρ (u·n)₋ v)
//!         + ∫ τ (u·∇w)·r_M + ∫ ρ τ_c (∇·w)(∇·v + ∂φ/∂t)                       [SUPG, LSIC]
//!   R_q = ∫ q (∂φ/∂t + ∇·v) + ∫ (τ/ρ) ∇q·r_M                                      [PSPG]
//! with the strong momentum residual r_M = ρ(v − vⁿ)/Δt + ρ∇·(v ⊗ u) − 2η d(u)∇φ + ∇p − f − φρg
//! (with [`Properties::solid_pressure`], both R_w and r_M also get −(1 − φ)∇p: −φ∇p in all), and
//! the grains' implicit friction +β u in both (lumped in R_w).
//! (the second derivatives of P1 fields vanish), ∂φ/∂t = (φ − φⁿ)/Δt, and the element parameters
//! τ = [(2/Δt)² + (2|u|/h)² + (4ν/h²)²]^(−1/2), τ_c = |u| h min(½, |u| h / (6ν)), ν = η/ρ,
//! h the diameter of the disc of the triangle's area.
//!
//! Backflow stabilisation (Bazilevs et al. 2009; Esmaily Moghadam et al. 2011): where fluid enters
//! through an open boundary, (u·n)₋ = min(u·n, 0) < 0, the do-nothing condition lets the
//! advected kinetic energy ½ρ|u|²|u·n| flow in unchecked, and a circulation through the boundary
//! can feed itself until the solve diverges (the water surface above a collapsing column does
//! so). The term −β ρ (u·n)₋ v·w removes β ρ |u|²|u·n| there: with β ≥ ½ the boundary adds no
//! energy. It vanishes on outflow, so fully developed outflow is unchanged.

use crate::dual::{Dual, Scalar};

/// Unknowns of one element: (v_x, v_y, p) at each of its three nodes, index 3 i + c.
pub const DOFS: usize = 9;
pub type D = Dual<DOFS>;

/// The fluid's properties and model switches, as the solver keeps them from step to step. The
/// time step is not among them: each step is given its own ([`crate::solver::Fluid::advance`]),
/// and its elements see both as that step's [`Physics`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Properties {
    /// Density (kg/m³) and dynamic viscosity (Pa·s).
    pub rho: f64,
    pub eta: f64,
    /// Gravitational acceleration (m/s²).
    pub gravity: [f64; 2],
    /// Advection on (Navier–Stokes) or off (Stokes).
    pub advection: bool,
    /// The solid phase takes its share (1 − φ)∇p of the pressure gradient (coupled runs): the
    /// momentum equation gets −φ∇p in place of −∇p, and the grains receive −V_p∇p (their
    /// buoyancy) outside the reaction the fluid is sent. Equal in the continuum to carrying the
    /// pressure force in the reaction f, but implicit, so the pressure is hydrostatic to
    /// round-off at rest for any porosity, and there is no lag for the explicit coupling to
    /// build it up over the steps.
    pub solid_pressure: bool,
}

/// What the elements of one step share: the fluid's [`Properties`] and the step's length. Built
/// for each step ([`Properties::at_step`]), never stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Physics {
    pub fluid: Properties,
    /// Time step (s); `f64::INFINITY` drops the time derivatives (steady Stokes/Navier–Stokes).
    pub dt: f64,
}

impl Properties {
    /// The physics of one step of length `dt` (s).
    pub fn at_step(self, dt: f64) -> Physics {
        Physics { fluid: self, dt }
    }
}

/// Geometry and known nodal fields of one triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElementData {
    /// Gradients of the three shape functions (1/m).
    pub grad: [[f64; 2]; 3],
    pub area: f64,
    /// Porosity now and at the previous step.
    pub phi: [f64; 3],
    pub phi_old: [f64; 3],
    /// Superficial velocity at the previous step (m/s).
    pub v_old: [[f64; 2]; 3],
    /// External force density on the fluid (N/m³), e.g. the particles' reaction.
    pub force: [[f64; 2]; 3],
    /// Nodal friction coefficient β (kg/(m³·s)) of an implicit force −β u, u = v/φ, integrated
    /// with nodal (lumped) quadrature, ∫ N_i β u ≈ β_i u_i ∫N_i: the implicit part of the grains'
    /// drag, whose total Σ_i β_i u_i ∫N_i is then exactly what the grains receive.
    pub friction: [f64; 3],
    /// Per local edge k (nodes k, k+1): its outward normal times its length if it lies on an open
    /// boundary, else zero.
    pub open_edges: [[f64; 2]; 3],
    /// Per local edge k: the backflow coefficient β of its open boundary (0 elsewhere).
    pub backflow: [f64; 3],
}

/// Barycentric coordinates of the 3-point rule exact for quadratics (weights A/3).
const QUADRATURE: [[f64; 3]; 3] = [[2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0], [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0], [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0]];

/// The known fields of [`ElementData`] at one point of [`QUADRATURE`].
#[derive(Clone, Copy, Debug, PartialEq)]
struct Point {
    /// ∂φ/∂t (1/s), vⁿ (m/s), the body force −(f + φρg) (N/m³), β (kg/(m³·s)) and −(1 − φ), the
    /// factor of ∇p in the solid's share of the pressure gradient.
    dphi_dt: f64,
    v_old: [f64; 2],
    body: [f64; 2],
    friction: f64,
    solid_share: f64,
}

/// One element over one time step: the shape gradients and every factor of [`residual`] that
/// depends on the known fields and the physics but not on the unknowns, computed once per time
/// step by [`Element::new`] instead of at every Newton iteration. Each factor is the expression
/// the residual would otherwise evaluate, so the residual is the same to the last bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Element {
    grad: [[f64; 2]; 3],
    area: f64,
    /// 1/φ_i, for u_i = v_i/φ_i.
    inv_phi: [f64; 3],
    /// h, h/(6ν) and 4/h² of τ_c and τ; τ's steady part (2/Δt)² + (4ν/h²)².
    h: f64,
    h_over_6nu: f64,
    advective_scale: f64,
    tau_steady: f64,
    /// ∇φ (1/m), 2ηφ̄ (Pa·s) and the mean ∂φ/∂t (1/s).
    grad_phi: [f64; 2],
    viscosity: f64,
    dphi_dt_mean: f64,
    /// β_i A/3, the lumped implicit friction per node (kg/s/m).
    friction: [f64; 3],
    /// Per local edge: outward normal × length on an open boundary (zero elsewhere), ηφ_edge/2
    /// and −½βρ of its backflow term (zero without backflow).
    open_edges: [[f64; 2]; 3],
    edge_viscosity: [f64; 3],
    backflow: [f64; 3],
    points: [Point; 3],
}

impl Element {
    /// The element of the data `e` for a step with the physics `k`.
    pub fn new(e: &ElementData, k: &Physics) -> Self {
        let inv_dt = if k.dt.is_finite() { 1.0 / k.dt } else { 0.0 };
        let nu = k.fluid.eta / k.fluid.rho;
        let h = 2.0 * (e.area / std::f64::consts::PI).sqrt();
        let phi_mean = (e.phi[0] + e.phi[1] + e.phi[2]) / 3.0;
        let interp = |bary: &[f64; 3], vals: [f64; 3]| vals[0] * bary[0] + vals[1] * bary[1] + vals[2] * bary[2];
        let points = QUADRATURE.map(|bary| {
            let phi_q = interp(&bary, e.phi);
            let force = |a: usize| interp(&bary, [e.force[0][a], e.force[1][a], e.force[2][a]]);
            Point {
                dphi_dt: (phi_q - interp(&bary, e.phi_old)) * inv_dt,
                v_old: [0, 1].map(|a| interp(&bary, [e.v_old[0][a], e.v_old[1][a], e.v_old[2][a]])),
                body: [0, 1].map(|a| -(force(a) + phi_q * k.fluid.rho * k.fluid.gravity[a])),
                friction: interp(&bary, e.friction),
                solid_share: -(1.0 - phi_q),
            }
        });
        Self {
            grad: e.grad,
            area: e.area,
            inv_phi: e.phi.map(|phi| 1.0 / phi),
            h,
            h_over_6nu: h / (6.0 * nu),
            advective_scale: 4.0 / (h * h),
            tau_steady: (2.0 * inv_dt).powi(2) + (4.0 * nu / (h * h)).powi(2),
            grad_phi: (0..3).fold([0.0; 2], |g, i| [g[0] + e.phi[i] * e.grad[i][0], g[1] + e.phi[i] * e.grad[i][1]]),
            viscosity: 2.0 * k.fluid.eta * phi_mean,
            dphi_dt_mean: (0..3).map(|i| e.phi[i] - e.phi_old[i]).sum::<f64>() / 3.0 * inv_dt,
            friction: e.friction.map(|beta| beta * e.area / 3.0),
            open_edges: e.open_edges,
            edge_viscosity: std::array::from_fn(|i| k.fluid.eta * (0.5 * (e.phi[i] + e.phi[(i + 1) % 3])) * 0.5),
            backflow: e.backflow.map(|beta| if k.fluid.advection && beta > 0.0 { -0.5 * beta * k.fluid.rho } else { 0.0 }),
            points,
        }
    }
}

/// The element residual R_e(x) for the element unknowns `x` (on dual numbers the derivatives come
/// along), of the element `e` prepared with the physics `k`.
pub fn residual<T: Scalar>(e: &Element, k: &Physics, x: &[T; DOFS]) -> [T; DOFS] {
    let c = T::constant;
    let v = |i: usize, d: usize| x[3 * i + d];
    let p = |i: usize| x[3 * i + 2];
    let inv_dt = if k.dt.is_finite() { 1.0 / k.dt } else { 0.0 };
    // Nodal interstitial velocity u_i = v_i / φ_i; its (constant) gradient and divergence.
    let u: [[T; 2]; 3] = std::array::from_fn(|i| [v(i, 0) * e.inv_phi[i], v(i, 1) * e.inv_phi[i]]);
    let grad_of = |f: [T; 3]| -> [T; 2] {
        let mut g = [T::ZERO; 2];
        for (fi, gi) in f.iter().zip(&e.grad) {
            g[0] += *fi * gi[0];
            g[1] += *fi * gi[1];
        }
        g
    };
    let grad_u = [grad_of(u.map(|ui| ui[0])), grad_of(u.map(|ui| ui[1]))]; // grad_u[a][b] = ∂u_a/∂x_b
    let grad_v = [grad_of(std::array::from_fn(|i| v(i, 0))), grad_of(std::array::from_fn(|i| v(i, 1)))];
    let grad_p = grad_of(std::array::from_fn(p));
    let div_u = grad_u[0][0] + grad_u[1][1];
    let div_v = grad_v[0][0] + grad_v[1][1];
    // d(u) = ½ (∇u + ∇uᵀ)
    let strain = [[grad_u[0][0], (grad_u[0][1] + grad_u[1][0]).scale(0.5)], [(grad_u[0][1] + grad_u[1][0]).scale(0.5), grad_u[1][1]]];

    let mut r = [T::ZERO; DOFS];
    // Element-constant terms: viscous stress, pressure, LSIC (τ_c at the centroid).
    let u_centroid = [(u[0][0] + u[1][0] + u[2][0]).scale(1.0 / 3.0), (u[0][1] + u[1][1] + u[2][1]).scale(1.0 / 3.0)];
    let speed_c = (u_centroid[0] * u_centroid[0] + u_centroid[1] * u_centroid[1]).sqrt();
    let tau_c = if k.fluid.advection { speed_c.scale(e.h) * (speed_c.scale(e.h_over_6nu)).min(c(0.5)) } else { T::ZERO };
    let continuity = div_v + e.dphi_dt_mean;
    let p_mean = (p(0) + p(1) + p(2)).scale(1.0 / 3.0);
    for i in 0..3 {
        let gw = e.grad[i];
        for a in 0..2 {
            // 2ηφ d(u) : ∇w, with ∫ φ = A φ̄ (φ is P1 and the rest constant).
            let viscous = (strain[a][0] * gw[0] + strain[a][1] * gw[1]).scale(e.viscosity);
            let pressure = p_mean * (-gw[a]);
            let lsic = tau_c * continuity * (k.fluid.rho * gw[a]);
            r[3 * i + a] += (viscous + pressure + lsic).scale(e.area);
        }
    }
    // Implicit friction with the grains, lumped: ∫ N_i β u ≈ β_i u_i A/3 per element.
    for i in 0..3 {
        for a in 0..2 {
            r[3 * i + a] += u[i][a].scale(e.friction[i]);
        }
    }
    // Open boundaries: −∫_Γ ηφ (∇u)ᵀn · w ds turns the natural condition of the stress form,
    // (2ηφ d(u) − p I) n = −p₀ n, into the do-nothing condition (ηφ ∇u − p I) n = −p₀ n, which
    // fully developed (e.g. Poiseuille) outflow satisfies.
    for (edge, ln) in e.open_edges.iter().enumerate() {
        if ln[0] == 0.0 && ln[1] == 0.0 {
            continue;
        }
        let (i, j) = (edge, (edge + 1) % 3);
        for a in 0..2 {
            let t = (grad_u[0][a] * ln[0] + grad_u[1][a] * ln[1]).scale(e.edge_viscosity[edge]);
            r[3 * i + a] += -t;
            r[3 * j + a] += -t;
        }
        // Backflow: −∫_Γ β ρ (u·n)₋ v·w ds, nodal quadrature (L/2 per end node).
        if e.backflow[edge] != 0.0 {
            for n in [i, j] {
                let inflow = (u[n][0] * ln[0] + u[n][1] * ln[1]).min(T::ZERO);
                for a in 0..2 {
                    r[3 * n + a] += (inflow * v(n, a)).scale(e.backflow[edge]);
                }
            }
        }
    }
    // Quadrature-point terms; τ's time and viscous parts, (2/Δt)² + (4ν/h²)², are the element's.
    let w = e.area / 3.0;
    let (rho_over_dt, inv_rho) = (k.fluid.rho * inv_dt, 1.0 / k.fluid.rho);
    for (bary, point) in QUADRATURE.iter().zip(&e.points) {
        let interp = |vals: [T; 3]| vals[0] * bary[0] + vals[1] * bary[1] + vals[2] * bary[2];
        let uq = [interp([u[0][0], u[1][0], u[2][0]]), interp([u[0][1], u[1][1], u[2][1]])];
        let vq = [interp([v(0, 0), v(1, 0), v(2, 0)]), interp([v(0, 1), v(1, 1), v(2, 1)])];
        let mut strong = [T::ZERO; 2];
        for a in 0..2 {
            // Time derivative, advection and body forces: the Galerkin terms integrated here.
            let mut local = (vq[a] + (-point.v_old[a])).scale(rho_over_dt);
            if k.fluid.advection {
                // ∇·(v ⊗ u)_a = (u·∇) v_a + v_a ∇·u
                local += (uq[0] * grad_v[a][0] + uq[1] * grad_v[a][1] + vq[a] * div_u).scale(k.fluid.rho);
            }
            local = local + c(point.body[a]);
            if k.fluid.solid_pressure {
                local = local + grad_p[a].scale(point.solid_share);
            }
            for i in 0..3 {
                r[3 * i + a] += local.scale(w * bary[i]);
            }
            let viscous = (strain[a][0] * e.grad_phi[0] + strain[a][1] * e.grad_phi[1]).scale(2.0 * k.fluid.eta);
            let friction = uq[a].scale(point.friction);
            strong[a] = local + friction + (-viscous) + grad_p[a];
        }
        // (2|u|/h)² from |u|² directly: no square root, and a derivative that stays finite at u = 0.
        let advective = if k.fluid.advection { (uq[0] * uq[0] + uq[1] * uq[1]).scale(e.advective_scale) } else { T::ZERO };
        let tau = (advective + e.tau_steady).sqrt().recip();
        for i in 0..3 {
            let gw = e.grad[i];
            // SUPG: τ (u·∇w) · r_M
            if k.fluid.advection {
                let u_grad_w = uq[0] * gw[0] + uq[1] * gw[1];
                for a in 0..2 {
                    r[3 * i + a] += (tau * u_grad_w * strong[a]).scale(w);
                }
            }
            // Continuity with PSPG: q (∂φ/∂t + ∇·v) + (τ/ρ) ∇q · r_M
            let pspg = (strong[0] * gw[0] + strong[1] * gw[1]) * tau.scale(inv_rho);
            r[3 * i + 2] += ((div_v + point.dphi_dt).scale(bary[i]) + pspg).scale(w);
        }
    }
    r
}
