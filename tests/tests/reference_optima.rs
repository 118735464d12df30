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

/// Exact DDP throughout (the schedule off).
fn exact_throughout() -> DdpOptions {
    DdpOptions {
        exact_below: f64::INFINITY,
        ..DdpOptions::default()
    }
}

fn problem<'a>(
    model: &'a dyn DynModel,
    params: &[f64],
    x0: Vec<f64>,
    horizon: usize,
) -> Problem<'a> {
    Problem::new(
        model,
        Discretization::euler(0.1),
        params.to_vec(),
        x0,
        horizon,
    )
    .unwrap()
}

#[test]
fn the_default_schedule_lands_on_the_optima_of_exact_ddp() {
    // Gauss–Newton steps until the residual is below `exact_below`, exact ones after: the same
    // local optimum as exact DDP from the first iteration, on cold swing-ups.
    let (cartpole, pendulum, arm) = (CartPole::new(), Pendulum::new(), ArmClosedForm::new());
    let mut cases: Vec<(String, Problem)> = Vec::new();
    for q0 in [0.0, -0.5, -0.25, 0.25, 0.5, 1.0] {
        let x0 = vec![0.0, q0, 0.0, 0.0];
        cases.push((
            format!("cart-pole q0 = {q0}"),
            problem(&cartpole, &CartPole::DEFAULTS, x0, 30),
        ));
    }
    for horizon in [10, 20, 40] {
        cases.push((
            format!("pendulum T = {horizon}"),
            problem(&pendulum, &Pendulum::DEFAULTS, vec![0.0, 0.0], horizon),
        ));
    }
    cases.push((
        "arm".into(),
        problem(
            &arm,
            &ArmClosedForm::DEFAULTS,
            vec![-FRAC_PI_2, 0.0, 0.0, 0.0],
            35,
        ),
    ));
    for (name, p) in &cases {
        let reference = solve(p, None, &exact_throughout()).unwrap();
        let sol = solve(p, None, &DdpOptions::default()).unwrap();
        let gap = sol
            .traj
            .u
            .iter()
            .zip(&reference.traj.u)
            .map(|(a, b)| (a - b).amax())
            .fold(0.0, f64::max);
        eprintln!(
            "{name}: cost {:.6} vs {:.6}, {} vs {} iterations, control gap {gap:.1e}",
            sol.cost, reference.cost, sol.iterations, reference.iterations
        );
        assert!(
            (sol.cost - reference.cost).abs() <= 1e-10 * reference.cost,
            "{name}"
        );
        assert!(gap <= 1e-6, "{name}: control gap {gap}");
        assert!(sol.pmp_residual <= 1e-9);
    }
    // A warm start is exact from its first iteration: identical to the schedule off.
    let (_, p) = &cases[3];
    let warm = solve(p, None, &DdpOptions::default()).unwrap().traj.u;
    let mut theta = CartPole::DEFAULTS.to_vec();
    theta[1] += 0.01;
    let p = problem(&cartpole, &theta, vec![0.0, 0.25, 0.0, 0.0], 30);
    let a = solve(&p, Some(&warm), &DdpOptions::default()).unwrap();
    let b = solve(&p, Some(&warm), &exact_throughout()).unwrap();
    assert_eq!(
        (a.cost, a.iterations, &a.traj.u),
        (b.cost, b.iterations, &b.traj.u)
    );
}
