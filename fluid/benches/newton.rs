//! Fluid benchmark: assembly, LU factorisation and solve time of one Newton step versus the
//! number of nodes, and the Re = 100 cavity to steady state. Writes JSON to
//! `target/bench/fluid.json` (or the path in GRAINFLOW_BENCH_OUT). `--quick`: up to 30k nodes;
//! `--sides 99,172`: only these n × n meshes.

use fluid::solver::{Fluid, NewtonSettings};
use serde_json::json;
use std::time::Instant;

#[path = "../tests/common/lid_driven.rs"]
mod lid_driven;

fn cavity(n: usize, re: f64, iterations: usize) -> Fluid {
    lid_driven::cavity(n, 1.0 / re, true, NewtonSettings { max_iterations: iterations, tolerance: 1e-8, absolute: 1e-13, reuse: None })
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick") || std::env::var("GRAINFLOW_BENCH_QUICK").is_ok();
    let args: Vec<String> = std::env::args().collect();
    let chosen: Option<Vec<usize>> = args.iter().position(|a| a == "--sides").map(|k| args[k + 1].split(',').map(|v| v.parse().expect("--sides: comma-separated mesh sides")).collect());
    let sides: &[usize] = match &chosen {
        Some(sides) => sides,
        None if quick => &[31, 54, 99, 172],
        None => &[31, 54, 99, 172, 315, 446],
    };
    let mut points = Vec::new();
    for &n in sides {
        let mut f = cavity(n, 100.0, 1);
        let nodes = f.mesh.nodes.len();
        let first = f.advance(0.01).unwrap();
        let steps = 5;
        let (mut assembly, mut factorisation, mut solve, mut total) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..steps {
            let start = Instant::now();
            let r = f.advance(0.01).unwrap();
            total += start.elapsed().as_secs_f64();
            assembly += r.assembly_seconds;
            factorisation += r.factorisation_seconds;
            solve += r.solve_seconds;
        }
        let k = steps as f64;
        eprintln!("{nodes} nodes: step {:.1} ms (assembly {:.1}, LU {:.1}, solve {:.1}); first step with the symbolic LU {:.1} ms", 1e3 * total / k, 1e3 * assembly / k, 1e3 * factorisation / k, 1e3 * solve / k, 1e3 * (first.assembly_seconds + first.factorisation_seconds + first.solve_seconds));
        points.push(json!({
            "nodes": nodes, "unknowns": f.unknowns(), "nonzeros": f.nonzeros(),
            "seconds_per_newton_step": total / k, "assembly_seconds": assembly / k,
            "factorisation_seconds": factorisation / k, "solve_seconds": solve / k,
            "first_step_seconds_with_symbolic_lu": first.assembly_seconds + first.factorisation_seconds + first.solve_seconds,
        }));
    }
    // Least-squares slope of log(time) against log(nodes).
    let xy: Vec<(f64, f64)> = points.iter().map(|p| (p["nodes"].as_f64().unwrap().ln(), p["seconds_per_newton_step"].as_f64().unwrap().ln())).collect();
    let m = xy.len() as f64;
    let (sx, sy) = xy.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let slope = xy.iter().map(|p| (p.0 - sx / m) * (p.1 - sy / m)).sum::<f64>() / xy.iter().map(|p| (p.0 - sx / m).powi(2)).sum::<f64>();
    eprintln!("cost ∝ nodes^{slope:.2}");
    let mut f = cavity(64, 100.0, 10);
    let start = Instant::now();
    let (steps, steady) = f.solve_steady(0.1, 10.0, 1e-8, 400).unwrap();
    let cavity_seconds = start.elapsed().as_secs_f64();
    eprintln!("cavity Re 100, 64×64, to steady state: {cavity_seconds:.2} s, {steps} pseudo-time steps");
    let report = json!({
        "bench": "fluid/benches/newton.rs",
        "newton_step_vs_nodes": { "mesh": "unit cavity, structured n × n, Re = 100, dt = 0.01 s, one Newton iteration per step, mean of 5 steps after the first", "points": points, "exponent": slope },
        "cavity_re100_steady": { "mesh": "64 × 64", "seconds": cavity_seconds, "pseudo_time_steps": steps, "steady": steady },
    });
    let out = std::env::var("GRAINFLOW_BENCH_OUT").unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../target/bench/fluid.json").into());
    std::fs::create_dir_all(std::path::Path::new(&out).parent().unwrap()).unwrap();
    std::fs::write(&out, serde_json::to_string_pretty(&report).unwrap()).unwrap();
    eprintln!("wrote {out}");
}
