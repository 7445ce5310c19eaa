//! Closed-form solution of the 2D frictional contact problem of one contact
//! (all other contacts frozen), Jean 2010; docs/design.md §2.3.

/// U = U_free + W P for one contact, with U_free,n already shifted by g/Δt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalProblem {
    pub u_free_n: f64,
    pub u_free_t: f64,
    pub w_nn: f64,
    pub w_nt: f64,
    pub w_tt: f64,
    pub mu: f64,
}

/// Impulse (P_n, P_t) satisfying the perfectly inelastic Signorini law (U_n⁺ ≥ 0, P_n ≥ 0,
/// U_n⁺ P_n = 0) and Coulomb's law (|P_t| ≤ μ P_n, sliding ⇒ P_t = −μ P_n sign U_t⁺):
/// (a) U_free,n ≥ 0: open, P = 0;
/// (b) stick, P = −W⁻¹ U_free, if P_n > 0 and |P_t| ≤ μ P_n;
/// (c) slide, P_t = s μ P_n, P_n = −U_free,n / (W_nn + s μ W_nt), with s = ±1 such that
///     U_t⁺ = U_free,t + (W_nt + s μ W_tt) P_n has the sign −s.
/// With W_nt = 0 (single disks) it reduces to the projection P_t = clamp(−U_free,t/W_tt, ±μ P_n);
/// with μ = 0 to P_n = −U_free,n / W_nn.
#[inline]
pub fn solve_local(p: &LocalProblem) -> (f64, f64) {
    if p.u_free_n >= 0.0 {
        return (0.0, 0.0);
    }
    if p.mu == 0.0 {
        return (-p.u_free_n / p.w_nn, 0.0);
    }
    if p.w_nt == 0.0 {
        let pn = -p.u_free_n / p.w_nn;
        let bound = p.mu * pn;
        return (pn, (-p.u_free_t / p.w_tt).clamp(-bound, bound));
    }
    let det = p.w_nn * p.w_tt - p.w_nt * p.w_nt;
    if det > 0.0 {
        let pn = -(p.w_tt * p.u_free_n - p.w_nt * p.u_free_t) / det;
        let pt = -(p.w_nn * p.u_free_t - p.w_nt * p.u_free_n) / det;
        if pn > 0.0 && pt.abs() <= p.mu * pn {
            return (pn, pt);
        }
    }
    // Sliding: try the direction that opposes the free tangential velocity first.
    let first = if p.u_free_t > 0.0 { -1.0 } else { 1.0 };
    for s in [first, -first] {
        let denom = p.w_nn + s * p.mu * p.w_nt;
        if denom <= 0.0 {
            continue;
        }
        let pn = -p.u_free_n / denom;
        let ut = p.u_free_t + (p.w_nt + s * p.mu * p.w_tt) * pn;
        if pn > 0.0 && s * ut <= 0.0 {
            return (pn, s * p.mu * pn);
        }
    }
    // Unreachable for a positive definite W and finite μ; keep the normal projection then.
    (-p.u_free_n / p.w_nn, 0.0)
}
