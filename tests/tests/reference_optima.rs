//! The solver reaches the optima IPOPT finds on the same discretized problems (Euler, dt 0.1,
//! g = 10), and certifies them with the PMP residual.

use oclab_envs::{ArmClosedForm, CartPole, Pendulum};
use oclab_oc::{solve, DdpOptions, Discretization, DynModel, Hessian, Problem};
use std::f64::consts::FRAC_PI_2;

fn check(model: &dyn DynModel, params: &[f64], x0: Vec<f64>, horizon: usize, reference: f64) {
    let problem = Problem::new(
        model,
        Discretization::euler(0.1),
        params.to_vec(),
        x0,
        horizon,
    )
    .unwrap();
    for hessian in [Hessian::Exact, Hessian::GaussNewton] {
        let opts = DdpOptions {
            hessian,
            ..DdpOptions::default()
        };
        let sol = solve(&problem, None, &opts).unwrap();
        let rel = (sol.cost - reference).abs() / reference;
        eprintln!(
            "{hessian:?}: cost {:.6} ({} iterations, residual {:.1e})",
            sol.cost, sol.iterations, sol.pmp_residual
        );
        assert!(
            rel < 1e-4,
            "{hessian:?}: cost {} vs reference {reference}",
            sol.cost
        );
        assert!(sol.pmp_residual <= 1e-9);
    }
}

#[test]
fn pendulum_from_rest() {
    check(
        &Pendulum::new(),
        &Pendulum::DEFAULTS,
        vec![0.0, 0.0],
        20,
        465.0328,
    );
}

#[test]
fn pendulum_from_one_radian() {
    check(
        &Pendulum::new(),
        &Pendulum::DEFAULTS,
        vec![1.0, 0.0],
        20,
        216.5721,
    );
}

#[test]
fn cartpole_swing_up() {
    check(
        &CartPole::new(),
        &CartPole::DEFAULTS,
        vec![0.0; 4],
        30,
        619.5673,
    );
}

#[test]
fn arm_reach() {
    check(
        &ArmClosedForm::new(),
        &ArmClosedForm::DEFAULTS,
        vec![-FRAC_PI_2, 0.0, 0.0, 0.0],
        35,
        110.4983,
    );
}
