//! Global contact solve: non-linear Gauss–Seidel over the contacts, driven either by a queue
//! (Constant et al. 2018) or by plain sweeps. Stages: warm start, relax until converged.

use super::{solve_local, Bodies, Contact, LocalProblem};
use crate::geometry::{perp, Vec2};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Order in which the Gauss–Seidel iteration visits contacts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverMethod {
    /// FIFO of contacts; a contact whose impulse changed re-queues its neighbours.
    Queue,
    /// Sweeps over every contact until a whole sweep changes nothing.
    Sweep,
}

/// The `[solver]` section of a scene, as the contact solve and the world read it (one struct from
/// the scene file down; defaults in [`SolverSettings::default`], documented key by key in
/// `examples/reference.toml`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// `queue` (Constant et al. 2018) or `sweep` (plain non-linear Gauss–Seidel).
    pub method: SolverMethod,
    /// Geometric tolerance (m): gaps within ±tolerance/2 count as closed and the solve stops when
    /// every contact's law holds to (tolerance/2)/Δt in velocity, so that no interpenetration at the
    /// end of the step exceeds the tolerance.
    pub tolerance: f64,
    /// Work cap: at most this many local solves per contact before reporting non-convergence.
    pub max_work_per_contact: usize,
    /// Alert distance (m) of the broad phase; `None`: the largest disk radius (the scene builder
    /// gives the world the resolved value).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alert_distance: Option<f64>,
    /// A non-converged sub-step is redone as two half steps, at most this many times in a row
    /// (the world's sub-step loop reads it).
    pub max_halvings: u32,
    /// Fraction of the velocity tolerance (tolerance/2)/Δt that a contact's normal drift may
    /// reach before the contact is relaxed again (its tangential drift may reach the whole
    /// tolerance); in (0, 1]. Queue only (a sweep stops once no relative velocity changes by more
    /// than the tolerance). See [`NORMAL_RESIDUAL`].
    pub normal_residual: f64,
    /// Relative accuracy η of the normal law: the normal residual is held to η times the RMS
    /// speed of the grains, within [`REST_RESIDUAL`] and `normal_residual` times the velocity
    /// tolerance; ≥ 0 (0: always `normal_residual`). See [`RELATIVE_RESIDUAL`].
    pub relative_residual: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self { method: SolverMethod::Queue, tolerance: 1e-6, max_work_per_contact: 300, alert_distance: None, max_halvings: 4, normal_residual: NORMAL_RESIDUAL, relative_residual: RELATIVE_RESIDUAL }
    }
}

impl SolverSettings {
    /// `method` to `tolerance` (m) within `max_work_per_contact`, the other keys at their defaults.
    pub fn new(method: SolverMethod, tolerance: f64, max_work_per_contact: usize) -> Self {
        Self { method, tolerance, max_work_per_contact, ..Self::default() }
    }
}

/// What one contact solve did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SolveReport {
    pub local_solves: u64,
    pub converged: bool,
}

/// Solves all contacts of one step in place: on return every body velocity is post-contact
/// (u⁺) and every contact holds its impulse P. Contacts arrive with the previous step's
/// impulses (warm start) or zero.
pub fn solve_contacts(contacts: &mut [Contact], bodies: &mut Bodies, dt: f64, settings: &SolverSettings) -> SolveReport {
    warm_start(contacts, bodies);
    // The tolerance is split in two halves: gaps within ±tol/2 count as closed (no push-out of
    // a penetration that small, no pull-in across a gap that small), and each contact's law is
    // met to (tol/2)/Δt in velocity. The end-of-step gap is then ≥ −tol, and a packing at rest
    // is an exact fixed point of the step instead of jittering at the tolerance.
    let half = 0.5 * settings.tolerance;
    for c in contacts.iter_mut() {
        c.closing_rate = c.gap.signum() * (c.gap.abs() - half).max(0.0) / dt;
    }
    let tol_velocity = half / dt;
    let cap = (settings.max_work_per_contact as u64).saturating_mul(contacts.len() as u64);
    let friction = contacts.iter().any(|c| c.mu > 0.0);
    match (settings.method, friction) {
        (SolverMethod::Queue, true) => relax_queue::<true>(contacts, bodies, tol_velocity, normal_residual(bodies, tol_velocity, settings), cap),
        (SolverMethod::Queue, false) => relax_queue::<false>(contacts, bodies, tol_velocity, normal_residual(bodies, tol_velocity, settings), cap),
        (SolverMethod::Sweep, true) => relax_sweeps::<true>(contacts, bodies, tol_velocity, cap),
        (SolverMethod::Sweep, false) => relax_sweeps::<false>(contacts, bodies, tol_velocity, cap),
    }
}

/// Warm start: u ← u + M⁻¹ Hᵀ P_prev for every contact.
fn warm_start(contacts: &[Contact], bodies: &mut Bodies) {
    for c in contacts {
        if c.impulse_n != 0.0 || c.impulse_t != 0.0 {
            c.apply_impulse(bodies, c.impulse_n, c.impulse_t);
        }
    }
}

/// The local solution for contact `c` given the other contacts' current impulses:
/// U_free = U − W P_c + (closing rate, 0), then the closed-form law. Returns the impulse increment
/// (ΔP_n, ΔP_t) and |W ΔP|_∞, the change it makes to the contact's relative velocity (m/s).
/// `FRICTION = false` solves the normal row only (μ = 0 everywhere).
#[inline]
fn local_increment<const FRICTION: bool>(c: &Contact, bodies: &Bodies) -> (f64, f64, f64) {
    let (increment, _) = local_solution::<FRICTION>(c, bodies);
    increment
}

/// [`local_increment`], and the relative velocity U + W ΔP the contact has at its local solution.
#[inline]
fn local_solution<const FRICTION: bool>(c: &Contact, bodies: &Bodies) -> ((f64, f64, f64), [f64; 2]) {
    let (pn, pt) = (c.impulse_n, c.impulse_t);
    let (un, ut) = c.relative_velocity(bodies);
    let u_free_n = un - c.w_nn * pn - c.w_nt * pt + c.closing_rate;
    let (new_pn, new_pt) = if FRICTION {
        solve_local(&LocalProblem {
            u_free_n,
            u_free_t: ut - c.w_nt * pn - c.w_tt * pt,
            w_nn: c.w_nn,
            w_nt: c.w_nt,
            w_tt: c.w_tt,
            mu: c.mu,
        })
    } else {
        ((-u_free_n / c.w_nn).max(0.0), 0.0)
    };
    let (dpn, dpt) = (new_pn - pn, new_pt - pt);
    let (dun, dut) = (c.w_nn * dpn + c.w_nt * dpt, c.w_nt * dpn + c.w_tt * dpt);
    let change = if FRICTION { dun.abs().max(dut.abs()) } else { dun.abs() };
    ((dpn, dpt, change), [un + dun, ut + dut])
}

/// One local Gauss–Seidel update of contact `c`; returns the change of its relative velocity.
#[inline]
fn relax_one<const FRICTION: bool>(c: &mut Contact, bodies: &mut Bodies) -> f64 {
    let (dpn, dpt, change) = local_increment::<FRICTION>(c, bodies);
    if change > 0.0 {
        c.add_impulse(bodies, dpn, dpt);
    }
    change
}

/// A contact whose normal impulse increment has changed sign this many times in a row is
/// oscillating, and is under-relaxed by RELAXATION for the rest of the solve. The damping sticks:
/// the half step itself gives a same-sign increment, and a contact released at its first one can
/// cycle for ever with another sliding contact between the same two grains.
const OSCILLATING_AFTER: u8 = 4;
const RELAXATION: f64 = 0.5;

/// Default of [`SolverSettings::normal_residual`]: a contact is relaxed again once its normal
/// drift reaches half the velocity tolerance. Normal residuals add up coherently along the load
/// paths of a pile (every contact of a column under gravity lags the same way), so at the full
/// tolerance a pile at rest keeps a whole-pile motion of about L (tolerance/2)/Δt over L layers;
/// tangential residuals do not stack that way. This only queues contacts earlier: the stop stays
/// within the tolerance. Deep piles also need [`RELATIVE_RESIDUAL`] to rest.
pub const NORMAL_RESIDUAL: f64 = 0.5;

/// Default of [`SolverSettings::relative_residual`]: the normal residual allowed in a solve is
/// η v_rms, v_rms = (Σ (m u² + I ω²) / Σ m)^½ over the grains as they enter it, clamped to
/// [`REST_RESIDUAL`] and [`NORMAL_RESIDUAL`] times (tolerance/2)/Δt — a relative criterion with an
/// absolute floor, as in LMGC90's quadratic-mean convergence test. No fixed fraction serves both
/// regimes: a deep pile rests only with a tight residual (its errors add up along its load paths
/// and open contacts), while the queue converges slowly towards a tight tolerance in a dense flow,
/// which needs no more accuracy than a small fraction of its speed. η = 0.01 lets deep piles rest
/// and keeps dense collapses fast; it costs more local solves in slow flows, and 0.03 is too loose
/// for the deepest bench pile.
pub const RELATIVE_RESIDUAL: f64 = 0.01;

/// The floor of the normal residual, as a fraction of the velocity tolerance: tight enough for the
/// deep lattice piles of the solver bench (3k and 10k disks) to come to rest; 0.1 is not.
pub const REST_RESIDUAL: f64 = 0.03;

/// The normal residual (m/s) the queue allows in this solve ([`RELATIVE_RESIDUAL`]), from the
/// bodies' velocities as the solve starts (free velocities plus the warm start).
fn normal_residual(bodies: &Bodies, tol_velocity: f64, settings: &SolverSettings) -> f64 {
    let most = settings.normal_residual * tol_velocity;
    if settings.relative_residual == 0.0 {
        return most;
    }
    let v_rms = (2.0 * bodies.kinetic_energy() / bodies.dynamic_mass().max(f64::MIN_POSITIVE)).sqrt();
    (settings.relative_residual * v_rms).clamp((REST_RESIDUAL * tol_velocity).min(most), most)
}

/// Queue-driven Gauss–Seidel (Constant et al. 2018), in three stages: one plain sweep over
/// every contact ([`sweep_once`]), the exact drift of each since its update there
/// ([`queue_drifting`]), which queues the contacts it left out of tolerance, then the queue. A
/// popped contact is relaxed exactly. Each relaxation changes its bodies' velocities by (Δu, Δω), which
/// changes the relative velocity of every other contact o of those bodies by exactly
/// ΔU_o = H_o (Δu, Δω); these changes accumulate per contact, with their signs, since its own last
/// relaxation, and a contact is queued again once its accumulated change exceeds the velocity
/// tolerance (tolerance/2)/Δt in either component ([`SolverSettings::normal_residual`] of it in the
/// normal one; the normal one only for a contact left open, [`kept_drift`]).
/// When the queue empties, every contact's relative velocity is within that tolerance of one
/// that satisfies its law, i.e. every law holds to within half the geometric tolerance in
/// position over the step. (Accumulating the signs keeps changes that cancel, from the two sides
/// of a grain say, from counting twice.)
///
/// The first sweep is the queue's first pass without its bookkeeping: a warm-started contact
/// usually needs its one relaxation and no more, and booking a relaxation's drifts (its bodies'
/// every other contact) costs several times the local solve itself. In a flow most of the work is
/// in the queue, where the sweep saves little.
fn relax_queue<const FRICTION: bool>(contacts: &mut [Contact], bodies: &mut Bodies, tol: f64, tol_normal: f64, cap: u64) -> SolveReport {
    let adjacency = Adjacency::new(contacts, bodies);
    let mut solution = vec![[0.0f64; 2]; contacts.len()];
    let signs = sweep_once::<FRICTION>(contacts, bodies, &mut solution);
    // Per contact: the change (ΔU_n, ΔU_t) of its relative velocity since its last relaxation
    // (QUEUED while it waits in the queue).
    let (mut queue, mut drift) = queue_drifting::<FRICTION>(contacts, bodies, &solution, tol, tol_normal);
    // Per contact: sign of its last normal impulse increment, and how many sign flips in a row.
    let mut last_sign = signs;
    let mut flips = vec![0u8; contacts.len()];
    let mut work = contacts.len() as u64;
    while let Some(ci) = queue.pop_front() {
        if work >= cap {
            return SolveReport { local_solves: work, converged: false };
        }
        let ci = ci as usize;
        work += 1;
        let c = &mut contacts[ci];
        let (mut dpn, mut dpt, change) = local_increment::<FRICTION>(c, bodies);
        drift[ci] = kept_drift([0.0, 0.0], c.impulse_n + dpn);
        if change == 0.0 {
            continue;
        }
        let sign = dpn.signum();
        flips[ci] = if sign * last_sign[ci] < 0.0 || flips[ci] >= OSCILLATING_AFTER { flips[ci].saturating_add(1) } else { 0 };
        last_sign[ci] = sign;
        if flips[ci] >= OSCILLATING_AFTER {
            // Under-relaxation P ← P + ω (P_local − P): a convex combination of two admissible
            // impulses stays admissible and the fixed point is unchanged, but the cycles that
            // frictional Gauss–Seidel can fall into are damped (monotone, slow convergence is
            // left at full steps). Its relative velocity is then left at −(1 − ω) W ΔP from
            // its local solution, counted as its drift.
            let left = 1.0 - RELAXATION;
            drift[ci] = [-left * (c.w_nn * dpn + c.w_nt * dpt), -left * (c.w_nt * dpn + c.w_tt * dpt)];
            dpn *= RELAXATION;
            dpt *= RELAXATION;
            if left * change > tol {
                drift[ci] = QUEUED;
                queue.push_back(ci as u32);
            }
        }
        c.add_impulse(bodies, dpn, dpt);
        let c = contacts[ci];
        let f = c.normal * dpn + perp(c.normal) * dpt;
        // The relaxed contact's own rows leave its drift alone: NaN absorbs them (QUEUED).
        let own = std::mem::replace(&mut drift[ci], QUEUED);
        for (body, side, spin) in [(c.a, 1.0, c.an * dpn + c.at * dpt), (c.b, -1.0, c.bn * dpn + c.bt * dpt)] {
            let k = body as usize;
            let (du, dw) = (f * (side * bodies.inv_mass[k]), side * bodies.inv_inertia[k] * spin);
            for row in adjacency.of(k) {
                let d = &mut drift[row.contact as usize];
                d[0] += du.dot(&row.n) + dw * row.cn;
                if FRICTION {
                    d[1] += du.dot(&perp(row.n)) + dw * row.ct;
                }
                if out_of_tolerance(d, tol, tol_normal) {
                    *d = QUEUED;
                    queue.push_back(row.contact);
                }
            }
        }
        drift[ci] = own;
    }
    SolveReport { local_solves: work, converged: true }
}

/// The drift of a contact in the queue: NaN stays NaN whatever is added to it and fails every
/// comparison, so a queued contact is never queued twice, without a flag to read in the
/// propagation loop (its drift is set to zero when it is popped).
const QUEUED: [f64; 2] = [f64::NAN, f64::NAN];

/// The drift `drift` a contact keeps while its normal impulse is `impulse_n`: as it is, or for an
/// open contact (P_n = 0) with a NaN tangential part. An open contact's law, P = 0 with
/// u_free,n ≥ 0, holds whatever its tangential velocity, so only its normal drift can queue it
/// again (a NaN tangential drift never does): queued on its tangential drift as well, it would be
/// relaxed to no change.
#[inline]
fn kept_drift(drift: [f64; 2], impulse_n: f64) -> [f64; 2] {
    if impulse_n == 0.0 { [drift[0], f64::NAN] } else { drift }
}

/// Whether a contact's drift (ΔU_n, ΔU_t) puts it back in the queue: its normal part beyond
/// `tol_normal` or its tangential part beyond `tol` (m/s); never for a queued one ([`QUEUED`]).
#[inline]
fn out_of_tolerance(drift: &[f64; 2], tol: f64, tol_normal: f64) -> bool {
    drift[0].abs() > tol_normal || drift[1].abs() > tol
}

/// Stage 1 of the queue: one Gauss–Seidel sweep over every contact in order, with no
/// bookkeeping, recording at `solution[c]` the relative velocity U_c + W_c ΔP_c that contact c had
/// at its local solution. Returns the sign of each contact's normal impulse increment (0 for a
/// contact left as it was).
fn sweep_once<const FRICTION: bool>(contacts: &mut [Contact], bodies: &mut Bodies, solution: &mut [[f64; 2]]) -> Vec<f64> {
    let mut signs = vec![0.0; contacts.len()];
    for ((c, u), sign) in contacts.iter_mut().zip(solution.iter_mut()).zip(signs.iter_mut()) {
        let ((dpn, dpt, change), at_solution) = local_solution::<FRICTION>(c, bodies);
        *u = at_solution;
        if change > 0.0 {
            c.add_impulse(bodies, dpn, dpt);
            *sign = dpn.signum();
        }
    }
    signs
}

/// Stage 2 of the queue: the exact drift of every contact since its update in the sweep,
/// ΔU_c = U_c − `solution[c]` (the later updates of the sweep moved its bodies), and the FIFO of
/// the contacts whose drift exceeds the tolerances, in reverse contact order: the sweep's last
/// contacts are the freshest, and a backward pass after the forward sweep (a symmetric
/// Gauss–Seidel) converges faster than one in contact order. Returns the queue and the drifts
/// ([`QUEUED`] for the queued contacts).
fn queue_drifting<const FRICTION: bool>(contacts: &[Contact], bodies: &Bodies, solution: &[[f64; 2]], tol: f64, tol_normal: f64) -> (VecDeque<u32>, Vec<[f64; 2]>) {
    let mut queue = VecDeque::new();
    let mut drift = vec![[0.0f64; 2]; contacts.len()];
    for (i, c) in contacts.iter().enumerate().rev() {
        let (un, ut) = c.relative_velocity(bodies);
        let d = [un - solution[i][0], if FRICTION { ut - solution[i][1] } else { 0.0 }];
        drift[i] = kept_drift(d, c.impulse_n);
        if out_of_tolerance(&drift[i], tol, tol_normal) {
            drift[i] = QUEUED;
            queue.push_back(i as u32);
        }
    }
    (queue, drift)
}

/// Plain non-linear Gauss–Seidel: sweep all contacts in order until one sweep changes no
/// relative velocity by more than the tolerance.
fn relax_sweeps<const FRICTION: bool>(contacts: &mut [Contact], bodies: &mut Bodies, tol: f64, cap: u64) -> SolveReport {
    let mut work = 0u64;
    loop {
        let mut change = 0.0f64;
        for c in contacts.iter_mut() {
            change = change.max(relax_one::<FRICTION>(c, bodies));
        }
        work += contacts.len() as u64;
        if change <= tol {
            return SolveReport { local_solves: work, converged: true };
        }
        if work >= cap {
            return SolveReport { local_solves: work, converged: false };
        }
    }
}

/// Contacts incident to each dynamic body, in compressed rows, each with its row of H for that
/// body (kinematic bodies have none: a wall's velocity never changes, so it propagates nothing).
struct Adjacency {
    start: Vec<u32>,
    list: Vec<Row>,
}

/// How body k's velocity enters contact o's relative velocity: U_o += ±(u_k·n_o + ω_k (r×n_o),
/// u_k·t_o + ω_k (r×t_o)), r the lever arm of k at o, + for o's body a, − for its body b; the
/// sign is folded into `n`, `cn` and `ct`.
struct Row {
    contact: u32,
    n: Vec2,
    cn: f64,
    ct: f64,
}

impl Adjacency {
    fn new(contacts: &[Contact], bodies: &Bodies) -> Self {
        let mut start = vec![0u32; bodies.len() + 1];
        for c in contacts {
            for k in [c.a as usize, c.b as usize] {
                if bodies.is_dynamic(k) {
                    start[k + 1] += 1;
                }
            }
        }
        for k in 0..bodies.len() {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut list = Vec::with_capacity(start[bodies.len()] as usize);
        list.resize_with(start[bodies.len()] as usize, || Row { contact: 0, n: Vec2::zeros(), cn: 0.0, ct: 0.0 });
        for (i, c) in contacts.iter().enumerate() {
            for (k, s, cn, ct) in [(c.a as usize, 1.0, c.an, c.at), (c.b as usize, -1.0, c.bn, c.bt)] {
                if bodies.is_dynamic(k) {
                    list[fill[k] as usize] = Row { contact: i as u32, n: c.normal * s, cn: s * cn, ct: s * ct };
                    fill[k] += 1;
                }
            }
        }
        Self { start, list }
    }

    fn of(&self, body: usize) -> &[Row] {
        &self.list[self.start[body] as usize..self.start[body + 1] as usize]
    }
}

