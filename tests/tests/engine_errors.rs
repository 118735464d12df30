//! The engine refuses bad input with clear errors instead of returning wrong trajectories.

use oclab_envs::Pendulum;
use oclab_oc::{
    solve, DdpOptions, Discretization, Model, ModelInfo, OcError, Problem, Scalar, Stage,
};

/// A pendulum whose dynamics blow up (division by zero) past |q| > 0.5.
struct Exploding {
    info: ModelInfo,
}

impl Model for Exploding {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], _p: &[D], dxdt: &mut [D]) {
        dxdt[0] = x[1];
        dxdt[1] = if x[0] > 0.5 {
            u[0] / (x[0] * 0.0)
        } else {
            u[0]
        };
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], _p: &[D]) -> D {
        (x[0] - 3.0) * (x[0] - 3.0) + u[0] * u[0] * 0.01
    }
    fn final_cost<D: Scalar>(&self, x: &[D], _p: &[D]) -> D {
        (x[0] - 3.0) * (x[0] - 3.0)
    }
}

#[test]
fn non_finite_model_is_an_error() {
    let model = Exploding {
        info: ModelInfo::new(&["q", "dq"], &["u"], &[]),
    };
    let problem = Problem::new(
        &model,
        Discretization::euler(0.1),
        vec![],
        vec![0.6, 0.0],
        10,
    )
    .unwrap();
    let err = problem.rollout(&problem.zero_controls()).unwrap_err();
    assert!(matches!(err, OcError::NonFinite { step: 1, .. }), "{err}");
    let err = solve(&problem, None, &DdpOptions::default()).unwrap_err();
    assert!(err.to_string().contains("non-finite"), "{err}");
}

#[test]
fn wrong_dimensions_and_domains_are_errors() {
    let model = Pendulum::new();
    let p = Pendulum::DEFAULTS.to_vec();
    let d = Discretization::euler(0.1);
    let e = Problem::new(&model, d, p.clone(), vec![0.0; 3], 20)
        .err()
        .unwrap();
    assert_eq!(e.to_string(), "initial state x0 has length 3, expected 2");
    let e = Problem::new(&model, d, p[..3].to_vec(), vec![0.0; 2], 20)
        .err()
        .unwrap();
    assert_eq!(e.to_string(), "parameter vector has length 3, expected 7");
    let e = Problem::new(&model, d, p.clone(), vec![0.0; 2], 0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("horizon"), "{e}");
    let e = Problem::new(
        &model,
        Discretization::euler(-0.1),
        p.clone(),
        vec![0.0; 2],
        5,
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("dt"), "{e}");
    let e = Problem::new(&model, d, p.clone(), vec![f64::NAN, 0.0], 5)
        .err()
        .unwrap();
    assert!(e.to_string().contains("not finite"), "{e}");
    let problem = Problem::new(&model, d, p, vec![0.0; 2], 5).unwrap();
    let e = problem
        .clone()
        .with_bounds(vec![1.0], vec![-1.0])
        .err()
        .unwrap();
    assert!(e.to_string().contains("lower bound"), "{e}");
    let e = problem.rollout(&problem.zero_controls()[..3]).unwrap_err();
    assert_eq!(e.to_string(), "control sequence has length 3, expected 5");
}

#[test]
fn iteration_cap_is_reported_not_hidden() {
    let model = Pendulum::new();
    let problem = Problem::new(
        &model,
        Discretization::euler(0.1),
        Pendulum::DEFAULTS.to_vec(),
        vec![0.0; 2],
        20,
    )
    .unwrap();
    let opts = DdpOptions {
        max_iterations: 2,
        ..DdpOptions::default()
    };
    match solve(&problem, None, &opts) {
        Err(OcError::IterationLimit {
            iterations: 2,
            residual,
            ..
        }) => assert!(residual > 1e-9),
        other => panic!("expected an iteration-limit error, got {other:?}"),
    }
}

#[test]
fn box_bounds_hold_and_the_residual_is_projected() {
    let model = Pendulum::new();
    let problem = Problem::new(
        &model,
        Discretization::euler(0.1),
        Pendulum::DEFAULTS.to_vec(),
        vec![0.0; 2],
        20,
    )
    .unwrap()
    .with_bounds(vec![-5.0], vec![5.0])
    .unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    assert!(sol.traj.u.iter().all(|u| u[0].abs() <= 5.0 + 1e-12));
    assert!(
        sol.traj.u.iter().any(|u| (u[0].abs() - 5.0).abs() < 1e-9),
        "the bound should be active"
    );
    assert!(sol.pmp_residual <= 1e-9);
    let unbounded = Problem::new(
        &model,
        Discretization::euler(0.1),
        Pendulum::DEFAULTS.to_vec(),
        vec![0.0; 2],
        20,
    )
    .unwrap();
    let free = solve(&unbounded, None, &DdpOptions::default()).unwrap();
    assert!(sol.cost > free.cost, "bounds cannot lower the optimal cost");
    // The auxiliary system refuses a trajectory with active bounds.
    let err = oclab_oc::optimal_sensitivity(&problem, &sol, &[0]).unwrap_err();
    assert!(matches!(err, OcError::ActiveBound { .. }), "{err}");
}
