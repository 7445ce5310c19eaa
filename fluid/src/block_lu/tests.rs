//! The block LU against a serial factorisation, against faer's LU, and its timings.

use super::plan::{Plan, Task};
use super::BlockLu;
use crate::system::tests::jacobian;
use crate::system::System;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::SparseColMatRef;
use faer::MatMut;
use std::time::Instant;

impl BlockLu {
    /// Flops of the supernodes of `task` and of its longest chain of dependent work (the time
    /// on unlimited threads).
    fn work_and_span(&self, task: &Task) -> (f64, f64) {
        let own: f64 = task.range.clone().map(|s| Plan::flops((self.ptr[s + 1] - self.ptr[s], self.begin[s + 1] - self.begin[s]))).sum();
        task.parts.iter().map(|p| self.work_and_span(p)).fold((own, own), |(w, s), (pw, ps)| (w + pw, s.max(own + ps)))
    }

    /// Stored entries of L and U.
    fn fill(&self) -> usize {
        self.values.len()
    }
}

/// The factorisation split into parallel tasks gives the factors of the serial postorder
/// loop, bit for bit.
#[test]
fn parallel_factorisation_is_the_serial_one() {
    let system = jacobian(40, false);
    let mut lu = BlockLu::new(&system.pattern).unwrap();
    assert!(lu.plan.parts.len() + lu.plan.parts.iter().map(|p| p.parts.len()).sum::<usize>() >= 2, "no parallel parts");
    lu.factorise(&system.values);
    let parallel: Vec<u64> = lu.values.iter().map(|v| v.to_bits()).collect();
    let n = lu.begin.len() - 1;
    let shapes: Vec<(usize, usize)> = (0..n).map(|s| (lu.ptr[s + 1] - lu.ptr[s], lu.begin[s + 1] - lu.begin[s])).collect();
    let mut parents = vec![None; n];
    for s in 0..n {
        for &c in &lu.children[lu.child_ptr[s]..lu.child_ptr[s + 1]] {
            parents[c] = Some(s);
        }
    }
    lu.plan = Plan::new(&shapes, &parents, &lu.child_ptr, &lu.children).leaf(0..n);
    lu.values.fill(0.0);
    lu.factorise(&system.values);
    assert!(lu.values.iter().zip(&parallel).all(|(v, &p)| v.to_bits() == p));
}

/// The block LU solves cavity- and tank-like Jacobians to round-off, with whole nodes in
/// every supernode, bit for bit the same when repeated, and agrees with faer's LU.
#[test]
fn block_lu_solves_jacobians() {
    for coupled in [false, true] {
        let mut system = jacobian(16, coupled);
        let lu = BlockLu::new(&system.pattern).unwrap();
        for s in 0..lu.begin.len() - 1 {
            let mut nodes: Vec<usize> = lu.perm[lu.begin[s]..lu.begin[s + 1]].iter().map(|&i| i / 3).collect();
            nodes.sort_unstable();
            assert!(nodes.chunks(3).all(|c| c.len() == 3 && c[0] == c[2]), "supernode {s} splits a node");
        }
        let b = system.residual.clone();
        system.solve().unwrap();
        let x = system.residual.clone();
        assert!(system.accurate(), "block LU not accurate");
        system.residual.copy_from_slice(&b);
        system.solve().unwrap();
        assert!(system.residual.iter().zip(&x).all(|(a, b)| a.to_bits() == b.to_bits()), "not deterministic");
        system.rhs.copy_from_slice(&b);
        let faer = Lu::try_new_with_symbolic(SymbolicLu::try_new(system.pattern.as_ref()).unwrap(), SparseColMatRef::new(system.pattern.as_ref(), &system.values)).unwrap();
        faer.solve_in_place(MatMut::from_column_major_slice_mut(&mut system.rhs, system.n_dofs, 1));
        let scale = system.rhs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(x.iter().zip(&system.rhs).all(|(a, b)| (a + b).abs() <= 1e-9 * scale), "block LU and faer's LU differ");
    }
}

/// Fastest of three: faer's sparse LU (as this solver used before the block LU) and the block
/// LU, symbolic + numeric factorisation, solve, stored factor entries, residual.
/// `SIDES=25,49,99,199 cargo test --release -p fluid --lib lu_timings -- --ignored --nocapture`
#[test]
#[ignore]
fn lu_timings() {
    let sides: Vec<usize> = std::env::var("SIDES").map_or(vec![25, 49, 99], |s| s.split(',').map(|v| v.parse().unwrap()).collect());
    let ms = |t: Instant| 1e3 * t.elapsed().as_secs_f64();
    for coupled in [false, true] {
        for &side in &sides {
            let mut system = jacobian(side, coupled);
            let (n, b) = (system.n_dofs, system.residual.clone());
            let relative_residual = |s: &mut System, x: &[f64]| {
                s.residual.copy_from_slice(x);
                s.rhs.copy_from_slice(&b);
                s.accurate();
                s.work.iter().map(|v| v * v).sum::<f64>().sqrt() / b.iter().map(|v| v * v).sum::<f64>().sqrt()
            };
            eprintln!("{} {n} unknowns, {} non-zeros", if coupled { "tank" } else { "cavity" }, system.nnz());
            let t = Instant::now();
            let symbolic = SymbolicLu::try_new(system.pattern.as_ref()).unwrap();
            let (symbolic_ms, mut best, mut x) = (ms(t), [f64::MAX; 2], b.clone());
            for _ in 0..3 {
                let t = Instant::now();
                let lu = Lu::try_new_with_symbolic(symbolic.clone(), SparseColMatRef::new(system.pattern.as_ref(), &system.values)).unwrap();
                best[0] = best[0].min(ms(t));
                x.copy_from_slice(&b);
                let t = Instant::now();
                lu.solve_in_place(MatMut::from_column_major_slice_mut(&mut x, n, 1));
                best[1] = best[1].min(ms(t));
            }
            eprintln!("  faer LU   symbolic {symbolic_ms:7.1} ms, numeric {:7.2} ms, solve {:6.2} ms, residual {:.0e}", best[0], best[1], relative_residual(&mut system, &x));
            let t = Instant::now();
            let mut lu = BlockLu::new(&system.pattern).unwrap();
            let (symbolic_ms, mut best, mut work) = (ms(t), [f64::MAX; 2], vec![0.0; n]);
            for _ in 0..3 {
                let t = Instant::now();
                lu.factorise(&system.values);
                best[0] = best[0].min(ms(t));
                x.copy_from_slice(&b);
                let t = Instant::now();
                lu.solve(&mut x, &mut work);
                best[1] = best[1].min(ms(t));
            }
            eprintln!("  block LU  symbolic {symbolic_ms:7.1} ms, numeric {:7.2} ms, solve {:6.2} ms, residual {:.0e}, L+U {} entries, {:.0} Mflop, {:.0} on the critical path", best[0], best[1], relative_residual(&mut system, &x), lu.fill(), 1e-6 * lu.work_and_span(&lu.plan).0, 1e-6 * lu.work_and_span(&lu.plan).1);
        }
    }
}
