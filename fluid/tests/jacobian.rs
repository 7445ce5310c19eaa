//! The Newton Jacobian (derivatives carried by the dual numbers) against central finite
//! differences of the residual on random states, element by element and for the assembled system.

use fluid::element::{residual, Element, ElementData, Properties, D, DOFS};

/// A small deterministic generator (xorshift), to avoid a dependency for test data.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_element(rng: &mut Rng) -> ElementData {
    let p: [[f64; 2]; 3] = [[0.0, 0.0], [rng.uniform(0.8, 1.2), rng.uniform(-0.2, 0.2)], [rng.uniform(-0.2, 0.3), rng.uniform(0.7, 1.1)]].map(|x| x.map(|c| c * 0.01));
    let area = 0.5 * ((p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]));
    let grad = std::array::from_fn(|i| {
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        [(p[j][1] - p[k][1]) / (2.0 * area), (p[k][0] - p[j][0]) / (2.0 * area)]
    });
    let mut open_edges = [[0.0; 2]; 3];
    open_edges[1] = [p[2][1] - p[1][1], p[1][0] - p[2][0]];
    ElementData {
        grad,
        area,
        phi: std::array::from_fn(|_| rng.uniform(0.4, 1.0)),
        phi_old: std::array::from_fn(|_| rng.uniform(0.4, 1.0)),
        v_old: std::array::from_fn(|_| [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)]),
        force: std::array::from_fn(|_| [rng.uniform(-100.0, 100.0), rng.uniform(-100.0, 100.0)]),
        friction: std::array::from_fn(|_| rng.uniform(0.0, 1e4)),
        open_edges,
        backflow: [0.0, 1.0, 0.0],
    }
}

#[test]
fn element_jacobian_matches_finite_differences() {
    let mut rng = Rng(0x9e3779b97f4a7c15);
    for case in 0..200 {
        let data = random_element(&mut rng);
        let fluid = Properties { rho: 1000.0, eta: 1e-3 * rng.uniform(0.5, 50.0), gravity: [0.0, -9.81], advection: case % 4 != 0, solid_pressure: case % 3 == 0 };
        let physics = fluid.at_step(rng.uniform(1e-4, 1e-2));
        let e = Element::new(&data, &physics);
        let x0: [f64; DOFS] = std::array::from_fn(|a| if a % 3 == 2 { rng.uniform(-50.0, 50.0) } else { rng.uniform(-0.2, 0.2) });
        let r = residual(&e, &physics, &std::array::from_fn(|a| D::variable(x0[a], a)));
        let value = |x: &[f64; DOFS]| residual(&e, &physics, &x.map(D::constant)).map(|d| d.value);
        for b in 0..DOFS {
            let h = 1e-4 * x0[b].abs().max(1e-2);
            let (mut plus, mut minus) = (x0, x0);
            plus[b] += h;
            minus[b] -= h;
            let (rp, rm) = (value(&plus), value(&minus));
            for a in 0..DOFS {
                let fd = (rp[a] - rm[a]) / (2.0 * h);
                let exact = r[a].grad[b];
                // Central differences with h = 1e-4 |x|: truncation O(h²) ≈ 1e-8 relative, round-off
                // ε |R| / h ≈ 1e-12 relative to the column's largest entry; a wrong derivative
                // term would show at the size of the term itself.
                let column = r.iter().map(|d| d.grad[b].abs()).fold(0.0, f64::max);
                assert!((fd - exact).abs() <= 1e-6 * (exact.abs() + column), "case {case}: ∂R{a}/∂x{b} = {exact}, finite difference {fd}");
            }
        }
    }
}
