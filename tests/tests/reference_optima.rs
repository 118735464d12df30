//! The solver reaches the optima IPOPT finds on the same discretized problems.

use oclab_envs::Pendulum;
use oclab_oc::{solve, DdpOptions, Discretization, Problem};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn pendulum_from_rest() {
    let model = Pendulum::new();
    let problem = Problem::new(&model, Discretization::euler(0.1), Pendulum::DEFAULTS.to_vec(), vec![0.0, 0.0], 20).unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    eprintln!("cost {} iters {} res {:e}", sol.cost, sol.iterations, sol.pmp_residual);
    assert!(rel(sol.cost, 465.0328) < 1e-4, "cost {}", sol.cost);
}
