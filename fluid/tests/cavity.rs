//! Lid-driven cavity against Ghia, Ghia & Shin (1982), centre-line profiles (data copied from
//! shared/reference/ghia.csv into tests/data/, with its source header; flagged points excluded).

use fluid::solver::NewtonSettings;

#[path = "common/lid_driven.rs"]
mod lid_driven;

/// (profile, coordinate, velocity) rows of Ghia's tables for one Re, unflagged only.
fn ghia(re: u32) -> Vec<(String, f64, f64)> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ghia.csv")).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("profile"))
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[1] == re.to_string() && f[5].is_empty())
        .map(|f| (f[0].to_string(), f[3].parse().unwrap(), f[4].parse().unwrap()))
        .collect()
}

/// Steady cavity at Reynolds number `re` on an n × n mesh; returns (RMS error, max error) of the
/// centre-line velocities against Ghia.
pub fn cavity(re: f64, n: usize) -> (f64, f64) {
    let newton = NewtonSettings { max_iterations: 10, tolerance: 1e-8, absolute: 1e-12, reuse: None };
    let mut f = lid_driven::cavity(n, 1.0 / re, true, newton);
    let (steps, steady) = f.solve_steady(0.1, 10.0, 1e-8, 400).unwrap();
    assert!(steady, "Re {re}: not steady after {steps} pseudo-time steps");
    let mut errors = Vec::new();
    for (profile, s, value) in ghia(re as u32) {
        let (point, component) = if profile == "u_on_x=0.5" { ([0.5, s], 0) } else { ([s, 0.5], 1) };
        let v = f.velocity_at(point).unwrap()[component];
        errors.push(v - value);
    }
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    eprintln!("Re {re}, {n}×{n}: {} points, rms {rms:.4}, max {max:.4}, {steps} steps", errors.len());
    (rms, max)
}

// Ghia's values come from a 129 × 129 (second-order) stream-function solution printed to 5
// digits; their own discretisation error is of order 1e-3 of the lid speed. A 64 × 64 P1 mesh
// (h = 1/64) resolves both centre-line profiles to a few 1e-3 (measured: Re 100 rms 0.0032, max
// 0.0081; Re 400 rms 0.0021, max 0.0050). The bounds below allow about twice that.

#[test]
fn cavity_re100_matches_ghia() {
    let (rms, max) = cavity(100.0, 64);
    assert!(rms < 0.006 && max < 0.015, "Re 100: rms {rms}, max {max}");
}

#[test]
fn cavity_re400_matches_ghia() {
    let (rms, max) = cavity(400.0, 64);
    assert!(rms < 0.006 && max < 0.015, "Re 400: rms {rms}, max {max}");
}

/// Long validation (`cargo test --release -p fluid --test cavity -- --ignored`): Re 1000 needs a
/// finer mesh for its thin wall layers.
#[test]
#[ignore = "long validation: run with --ignored"]
fn cavity_re1000_matches_ghia() {
    let (rms, max) = cavity(1000.0, 128);
    assert!(rms < 0.01 && max < 0.03, "Re 1000: rms {rms}, max {max}");
}
