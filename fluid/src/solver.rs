//! The fluid participant: `initialize → advance(dt) → finalize` around backward-Euler steps
//! solved by Newton's method with the exact Jacobian, or by modified Newton, which keeps a
//! factorised Jacobian across iterations and steps while it still contracts the residual.

use crate::boundary::{BoundaryCondition, BoundaryError, Constraints};
use crate::element::{Element, ElementData, Properties};
use crate::mesh::Mesh;
use crate::system::{dof, LinearError, System};
use std::time::Instant;

/// One pseudo-time step of [`Fluid::solve_steady_with`].
pub struct SteadyStep<'a> {
    pub step: usize,
    pub dt: f64,
    /// The step's Newton report (`None` when it blew up).
    pub report: Option<&'a StepReport>,
    /// max|Δv| / max|v| over an accepted step; `None` for a step redone with dt/2.
    pub change: Option<f64>,
}

/// How a steady solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SteadyOutcome {
    pub reached: bool,
    /// Pseudo-time steps taken (accepted and redone), and of them redone with a halved step.
    pub steps: usize,
    pub rejected_steps: usize,
    /// Last pseudo-time step (s) and max|Δv| / max|v| over the last accepted step.
    pub last_dt: f64,
    pub last_change: f64,
}

/// Newton iterations per time step: one (the linearised, cheap variant) or until the residual
/// falls below `tolerance` (relative to the first residual of the step, or absolute below
/// `absolute`).
///
/// `reuse`: modified Newton (Kelley 2003, *Solving nonlinear equations with Newton's method*,
/// §2.3 "the chord and Shamanskii methods"): an iteration solves with the factorised Jacobian J₀ of
/// an earlier iterate, x ← x − J₀⁻¹ R(x), costing a residual and two triangular solves instead of
/// an assembly of J and a factorisation. The iteration converges linearly, with the rate
/// ‖I − J₀⁻¹J‖, which is small while the state is close to where J₀ was formed (a few time steps
/// of a slow flow). J is formed afresh at the next iterate when an update with J₀ reduced ‖R‖ by
/// less than the factor `reuse` (0 < reuse < 1), when a step's Δt differs from J₀'s (the mass
/// term ρ/Δt is in J), and for a step's first iteration if J₀ is missing; an update with J₀ that
/// increased ‖R‖ is undone. `None`: a fresh Jacobian every iteration (Newton's method).
/// Either way the step stops at the same tolerance on the true residual.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonSettings {
    pub max_iterations: usize,
    pub tolerance: f64,
    pub absolute: f64,
    pub reuse: Option<f64>,
}

/// What one time step did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepReport {
    pub newton_iterations: usize,
    /// Of them, the iterations that formed and factorised a fresh Jacobian.
    pub jacobians: usize,
    /// ‖R‖₂ before the first and after the last Newton update.
    pub initial_residual: f64,
    pub final_residual: f64,
    pub converged: bool,
    pub assembly_seconds: f64,
    /// Sparse LU factorisation, and triangular solves (s).
    pub factorisation_seconds: f64,
    pub solve_seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum FluidError {
    #[error(transparent)]
    Boundary(#[from] BoundaryError),
    #[error(transparent)]
    Linear(#[from] LinearError),
    #[error("mesh: boundary edge {0} belongs to no triangle")]
    DanglingEdge(usize),
    #[error("porosity at node {node} is {value}: expected 0 < φ ≤ 1")]
    Porosity { node: usize, value: f64 },
    #[error("the Newton iteration produced a non-finite state at t = {time} s")]
    NonFinite { time: f64 },
}

/// State and set-up of the fluid solver. All state is plain data: velocity v (superficial),
/// pressure p, porosity φ (now and at the previous step), the external force density.
pub struct Fluid {
    pub mesh: Mesh,
    pub physics: Properties,
    pub newton: NewtonSettings,
    constraints: Constraints,
    system: System,
    geometry: Vec<([[f64; 2]; 3], f64)>,
    /// Per triangle, outward normal × length of its edges on open boundaries, and their backflow β.
    open_edges: Vec<([[f64; 2]; 3], [f64; 3])>,
    /// Time step of the Jacobian the system holds factorised (`None`: none yet) and whether it
    /// must be formed afresh at the next iteration (modified Newton). A cache: the converged
    /// steps agree to the Newton tolerance whichever Jacobian they started with, but not to the
    /// last bit, so a bit-identical restart from a checkpoint must also restore the state at
    /// which the kept Jacobian was formed, or checkpoint where it is refreshed.
    factorised_dt: Option<f64>,
    refresh: bool,
    /// Unknowns (v_x, v_y, p) per node.
    pub x: Vec<f64>,
    pub phi: Vec<f64>,
    pub phi_old: Vec<f64>,
    /// External force density on the fluid per node (N/m³).
    pub force: Vec<[f64; 2]>,
    /// Implicit friction with the grains per node, β_i (kg/(m³·s)): the momentum equation gets
    /// −β_i u_i (u = v/φ) at node i besides `force` ([`crate::element::ElementData::friction`]).
    pub friction: Vec<f64>,
    pub time: f64,
    pub steps: u64,
}

/// A snapshot of everything of a [`Fluid`] that evolves (for the predictor–corrector: step,
/// restore, step again). Restoring it makes the next steps identical to those after the snapshot.
#[derive(Clone, Debug, PartialEq)]
pub struct FluidState {
    pub x: Vec<f64>,
    pub phi: Vec<f64>,
    pub phi_old: Vec<f64>,
    pub force: Vec<[f64; 2]>,
    pub friction: Vec<f64>,
    pub time: f64,
    pub steps: u64,
    /// Target of the pinned pressure of a closed domain (moved by every zero-mean shift).
    pinned_pressure: f64,
}

impl Fluid {
    /// The fluid at rest with the hydrostatic pressure p = p₀ + ρ g·(x − x₀), (x₀, p₀) a node of
    /// the first open boundary and its pressure (closed domains: node 0 and the pinned level).
    /// A coupled run starts from it: the grains' buoyancy is then right from the first step
    /// instead of building up over the steps the explicit coupling needs to carry the pressure.
    pub fn set_hydrostatic(&mut self) {
        let (node, p0) = self.constraints.open_reference.unwrap_or((0, self.constraints.value[dof(0, 2)]));
        let (x0, g, rho) = (self.mesh.nodes[node], self.physics.gravity, self.physics.rho);
        for (n, x) in self.mesh.nodes.iter().enumerate() {
            self.x[dof(n, 0)] = 0.0;
            self.x[dof(n, 1)] = 0.0;
            self.x[dof(n, 2)] = p0 + rho * (g[0] * (x[0] - x0[0]) + g[1] * (x[1] - x0[1]));
        }
    }

    /// The evolving state, copied.
    pub fn state(&self) -> FluidState {
        FluidState {
            x: self.x.clone(),
            phi: self.phi.clone(),
            phi_old: self.phi_old.clone(),
            force: self.force.clone(),
            friction: self.friction.clone(),
            time: self.time,
            steps: self.steps,
            pinned_pressure: self.constraints.value[dof(0, 2)],
        }
    }

    /// Returns to a state taken by [`Fluid::state`] on this fluid.
    pub fn restore(&mut self, state: &FluidState) {
        self.x.clone_from(&state.x);
        self.phi.clone_from(&state.phi);
        self.phi_old.clone_from(&state.phi_old);
        self.force.clone_from(&state.force);
        self.friction.clone_from(&state.friction);
        self.time = state.time;
        self.steps = state.steps;
        self.constraints.value[dof(0, 2)] = state.pinned_pressure;
    }
}

impl Fluid {
    /// Sets up the solver on `mesh` with the boundary conditions, at rest, with φ = 1.
    pub fn initialize(mut mesh: Mesh, physics: Properties, newton: NewtonSettings, conditions: &[BoundaryCondition]) -> Result<Self, FluidError> {
        mesh.orient_boundary_edges().map_err(FluidError::DanglingEdge)?;
        let mut constraints = Constraints::new(&mesh, conditions)?;
        if !constraints.pressure_level_fixed {
            // Closed domain: the pressure is defined up to a constant. Node 0's continuity
            // equation is redundant (the equations sum to the compatibility condition) and is
            // replaced by pinning its pressure; every Newton update then shifts p to zero mean.
            constraints.fixed[dof(0, 2)] = true;
        }
        let system = System::new(&mesh);
        let geometry = (0..mesh.triangles.len()).map(|e| shape_gradients(&mesh, e)).collect();
        let open_edges = open_edges(&mesh, &constraints.open_boundaries);
        let n = mesh.nodes.len();
        let mut x = vec![0.0; system.n_dofs];
        for (i, &f) in constraints.fixed.iter().enumerate() {
            if f {
                x[i] = constraints.value[i];
            }
        }
        Ok(Self { mesh, physics, newton, constraints, system, geometry, open_edges, factorised_dt: None, refresh: true, x, phi: vec![1.0; n], phi_old: vec![1.0; n], force: vec![[0.0; 2]; n], friction: vec![0.0; n], time: 0.0, steps: 0 })
    }

    /// Sets the porosity now and at the previous step (a porosity that has not been changing).
    pub fn set_initial_porosity(&mut self, phi: &[f64]) -> Result<(), FluidError> {
        self.set_porosity(phi)?;
        self.phi_old.copy_from_slice(phi);
        Ok(())
    }

    /// Sets the porosity for the next step (the current one becomes φⁿ).
    pub fn set_porosity(&mut self, phi: &[f64]) -> Result<(), FluidError> {
        if let Some((node, &value)) = phi.iter().enumerate().find(|(_, &v)| !(v > 0.0 && v <= 1.0)) {
            return Err(FluidError::Porosity { node, value });
        }
        self.phi_old.clone_from(&self.phi);
        self.phi.copy_from_slice(phi);
        Ok(())
    }

    /// Number of unknowns and of stored Jacobian entries.
    pub fn unknowns(&self) -> usize {
        self.system.n_dofs
    }

    pub fn nonzeros(&self) -> usize {
        self.system.nnz()
    }

    /// Superficial velocity of node `n`.
    pub fn velocity(&self, n: usize) -> [f64; 2] {
        [self.x[dof(n, 0)], self.x[dof(n, 1)]]
    }

    pub fn pressure(&self, n: usize) -> f64 {
        self.x[dof(n, 2)]
    }

    /// One backward-Euler step of length `dt` (`f64::INFINITY`: a steady solve).
    pub fn advance(&mut self, dt: f64) -> Result<StepReport, FluidError> {
        let physics = self.physics.at_step(dt);
        let n = self.mesh.nodes.len();
        let v_old: Vec<[f64; 2]> = (0..n).map(|m| self.velocity(m)).collect();
        let data: Vec<Element> = self
            .mesh
            .triangles
            .iter()
            .zip(&self.geometry)
            .zip(&self.open_edges)
            .map(|((t, &(grad, area)), &(open_edges, backflow))| {
                let at = |f: &dyn Fn(usize) -> f64| t.map(|i| f(i as usize));
                let data = ElementData {
                    grad,
                    area,
                    phi: at(&|i| self.phi[i]),
                    phi_old: at(&|i| self.phi_old[i]),
                    v_old: t.map(|i| v_old[i as usize]),
                    force: t.map(|i| self.force[i as usize]),
                    friction: t.map(|i| self.friction[i as usize]),
                    open_edges,
                    backflow,
                };
                Element::new(&data, &physics)
            })
            .collect();
        let mut report = StepReport::default();
        let x_start = self.x.clone();
        self.refresh |= self.factorised_dt != Some(dt);
        // ‖R‖ before the last update made with a kept Jacobian, and the iterate it started from.
        let mut kept: Option<(f64, Vec<f64>)> = None;
        loop {
            let start = Instant::now();
            self.system.assemble_residual(&self.mesh, &data, &physics, &self.x, &self.constraints.fixed, &self.constraints.value);
            self.add_traction();
            report.assembly_seconds += start.elapsed().as_secs_f64();
            let norm = l2(&self.system.residual);
            if let (Some((before, x_before)), Some(reuse)) = (kept.take(), self.newton.reuse) {
                if norm > before {
                    // The kept Jacobian made things worse: back to the iterate before it.
                    self.x = x_before;
                    self.refresh = true;
                    continue;
                }
                self.refresh |= norm > reuse * before;
            }
            if report.newton_iterations == 0 {
                report.initial_residual = norm;
            }
            report.final_residual = norm;
            let done = norm <= self.newton.absolute || (report.newton_iterations > 0 && norm <= self.newton.tolerance * report.initial_residual);
            if done || report.newton_iterations >= self.newton.max_iterations {
                report.converged = done;
                break;
            }
            if self.refresh {
                let start = Instant::now();
                self.system.assemble(&self.mesh, &data, &physics, &self.x, &self.constraints.fixed, &self.constraints.value);
                self.add_traction();
                report.assembly_seconds += start.elapsed().as_secs_f64();
                let (factorisation, solve) = self.system.solve()?;
                report.factorisation_seconds += factorisation;
                report.solve_seconds += solve;
                (self.factorised_dt, self.refresh) = (Some(dt), self.newton.reuse.is_none());
                report.jacobians += 1;
            } else {
                report.solve_seconds += self.system.solve_again();
                kept = Some((norm, self.x.clone()));
            }
            for (xi, dx) in self.x.iter_mut().zip(&self.system.residual) {
                *xi += dx;
            }
            if !self.constraints.pressure_level_fixed {
                self.shift_to_zero_mean_pressure();
            }
            report.newton_iterations += 1;
            if !self.x.iter().all(|v| v.is_finite()) {
                if let Some((_, x_before)) = kept.take() {
                    (self.x, self.refresh) = (x_before, true);
                    continue;
                }
                self.x = x_start;
                return Err(FluidError::NonFinite { time: self.time });
            }
        }
        if dt.is_finite() {
            self.time += dt;
        }
        self.steps += 1;
        Ok(report)
    }

    /// Steady state by pseudo-transient continuation: backward-Euler steps, starting at `dt`,
    /// doubled after each step whose Newton iteration converged (up to `max_dt`) and halved (the
    /// step redone) after one that did not or blew up; stops when the velocity changes by less
    /// than `tolerance` × max|v| over a step. Returns the number of steps and whether it got there.
    pub fn solve_steady(&mut self, dt: f64, max_dt: f64, tolerance: f64, max_steps: usize) -> Result<(usize, bool), FluidError> {
        let outcome = self.solve_steady_with(dt, max_dt, tolerance, max_steps, |_| {})?;
        Ok((outcome.steps, outcome.reached))
    }

    /// [`Fluid::solve_steady`], reporting every pseudo-time step to `observe`.
    pub fn solve_steady_with(&mut self, mut dt: f64, max_dt: f64, tolerance: f64, max_steps: usize, mut observe: impl FnMut(&SteadyStep)) -> Result<SteadyOutcome, FluidError> {
        let n = self.mesh.nodes.len();
        let speed = |v: [f64; 2]| v[0].hypot(v[1]);
        let mut outcome = SteadyOutcome { reached: false, steps: 0, rejected_steps: 0, last_dt: dt, last_change: f64::NAN };
        for step in 1..=max_steps {
            outcome.steps = step;
            outcome.last_dt = dt;
            let saved = (self.x.clone(), self.time, self.steps);
            let before: Vec<[f64; 2]> = (0..n).map(|m| self.velocity(m)).collect();
            match self.advance(dt) {
                Ok(report) if report.converged => {
                    let scale = (0..n).map(|m| speed(self.velocity(m))).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
                    let change = (0..n).map(|m| speed([self.velocity(m)[0] - before[m][0], self.velocity(m)[1] - before[m][1]])).fold(0.0, f64::max);
                    outcome.last_change = change / scale;
                    observe(&SteadyStep { step, dt, report: Some(&report), change: Some(outcome.last_change) });
                    if change <= tolerance * scale {
                        outcome.reached = true;
                        return Ok(outcome);
                    }
                    dt = (2.0 * dt).min(max_dt);
                }
                result @ (Ok(_) | Err(FluidError::NonFinite { .. })) => {
                    (self.x, self.time, self.steps) = saved;
                    outcome.rejected_steps += 1;
                    observe(&SteadyStep { step, dt, report: result.as_ref().ok(), change: None });
                    dt *= 0.5;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(outcome)
    }

    /// Superficial velocity interpolated at `x`, if `x` is in the mesh.
    pub fn velocity_at(&self, x: [f64; 2]) -> Option<[f64; 2]> {
        let (t, l) = self.mesh.locate(x)?;
        let tri = self.mesh.triangles[t];
        Some((0..2).map(|c| (0..3).map(|k| l[k] * self.x[dof(tri[k] as usize, c)]).sum()).collect::<Vec<f64>>().try_into().expect("two components"))
    }

    /// p ← p − ∫p dΩ / |Ω| (the pinned node keeps the shifted value as its target).
    fn shift_to_zero_mean_pressure(&mut self) {
        let areas = &self.system.lumped_area;
        let mean = areas.iter().enumerate().map(|(n, a)| a * self.x[dof(n, 2)]).sum::<f64>() / areas.iter().sum::<f64>();
        for n in 0..self.mesh.nodes.len() {
            self.x[dof(n, 2)] -= mean;
        }
        self.constraints.value[dof(0, 2)] = self.x[dof(0, 2)];
    }

    /// Open boundaries: R_w += ∫_Γ p₀ (w·n) ds.
    fn add_traction(&mut self) {
        for (m, t) in self.constraints.traction.iter().enumerate() {
            for c in 0..2 {
                if !self.constraints.fixed[dof(m, c)] {
                    self.system.residual[dof(m, c)] += t[c];
                }
            }
        }
    }
}

/// Per triangle edge lying on one of the `open` boundaries (boundary, backflow β): its outward
/// normal × length and its β; zero for the other edges.
fn open_edges(mesh: &Mesh, open: &[(u32, f64)]) -> Vec<([[f64; 2]; 3], [f64; 3])> {
    let mut on_open = std::collections::HashMap::new();
    for e in &mesh.boundary_edges {
        if let Some(&(_, backflow)) = open.iter().find(|(b, _)| *b == e.boundary) {
            on_open.insert((e.nodes[0], e.nodes[1]), backflow);
        }
    }
    mesh.triangles
        .iter()
        .map(|t| {
            let edge = |k: usize| (t[k], t[(k + 1) % 3]);
            let normals = std::array::from_fn(|k| {
                let (a, b) = edge(k);
                if on_open.contains_key(&(a, b)) {
                    let (p, q) = (mesh.nodes[a as usize], mesh.nodes[b as usize]);
                    [q[1] - p[1], p[0] - q[0]]
                } else {
                    [0.0, 0.0]
                }
            });
            (normals, std::array::from_fn(|k| on_open.get(&edge(k)).copied().unwrap_or(0.0)))
        })
        .collect()
}

fn l2(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// ∇N_i of triangle `e` and its area: ∇N_i = (y_j − y_k, x_k − x_j) / (2A).
fn shape_gradients(mesh: &Mesh, e: usize) -> ([[f64; 2]; 3], f64) {
    let p = mesh.triangles[e].map(|i| mesh.nodes[i as usize]);
    let area = mesh.area(e);
    let grad = std::array::from_fn(|i| {
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        [(p[j][1] - p[k][1]) / (2.0 * area), (p[k][0] - p[j][0]) / (2.0 * area)]
    });
    (grad, area)
}
