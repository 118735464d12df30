//! Tests of the environments' `features` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::arm::{ArmFamily, ArmFeatures};
use oclab_envs::cartpole::CartPoleFeatures;
use oclab_envs::kit::features::*;
use oclab_envs::kit::rigid_body::quaternion_from_axis_angle;
use oclab_envs::pendulum::PendulumFeatures;
use oclab_envs::quadrotor::QuadrotorFeatures;
use oclab_envs::rocket::RocketFeatures;
use oclab_envs::{CartPole, Pendulum, Quadrotor, Rocket, UrdfArm};
use oclab_oc::finite_diff;
use oclab_oc::{solve, DdpOptions, Discretization, DynModel, Problem};
use oclab_oc::{Model, Stage};
use std::f64::consts::PI;

/// Worst relative difference of the stage and final costs of `a` (θ `pa`) and `b` (θ `pb`)
/// and of their dynamics, over a few states and controls.
fn cost_gap(
    a: &dyn DynModel,
    pa: &[f64],
    b: &dyn DynModel,
    pb: &[f64],
    xs: &[Vec<f64>],
    u: &[f64],
) -> f64 {
    let rel = |x: f64, y: f64| (x - y).abs() / y.abs().max(1.0);
    let mut worst = 0.0_f64;
    for x in xs {
        worst = worst
            .max(rel(
                a.stage_cost(Stage::default(), x, u, pa),
                b.stage_cost(Stage::default(), x, u, pb),
            ))
            .max(rel(a.final_cost(x, pa), b.final_cost(x, pb)));
        let (fa, fb) = (
            a.dynamics(Stage::default(), x, u, pa),
            b.dynamics(Stage::default(), x, u, pb),
        );
        assert_eq!(fa, fb, "the wrapper must not change the dynamics");
    }
    worst
}

fn rigid(r: [f64; 3], angle: f64) -> Vec<f64> {
    let mut x = r.to_vec();
    x.extend([0.3, -0.2, 0.5]);
    x.extend(quaternion_from_axis_angle(angle, [1.0, -1.0, 0.5]));
    x.extend([0.2, 0.1, -0.4]);
    x
}

#[test]
fn quadrotor_features_measure_from_their_goal_and_scale_their_squares() {
    // The thesis code's gate course: ½ rx² … and a landing point at (8, 8, 0).
    let f = QuadrotorFeatures {
        family: Family::Poly,
        goal: [8.0, 8.0, 0.0],
        square_factor: 0.5,
    };
    let x = rigid([1.0, 2.0, 3.0], 0.4);
    let u = [1.0, 2.0, 0.0, 2.0];
    assert_eq!(f.stage(&x, &u), vec![0.5, 1.0, 2.0, 2.0, 4.5, 3.0, 9.0]);
    let h = f.terminal(&x);
    assert_eq!(h[0], 49.0 + 36.0 + 9.0);
    assert_eq!(
        h[1..],
        QuadrotorFeatures::new(Family::Poly).terminal(&x)[1..]
    );
}

#[test]
fn distance_features_with_default_weights_are_the_environments_costs() {
    let pend = FeatureModel::new(
        Pendulum::new(),
        &Pendulum::DEFAULTS,
        &[0, 1, 2, 6],
        PendulumFeatures(Family::Distance),
    );
    let xs = [vec![0.3, -1.2], vec![2.9, 0.4]];
    let gap = cost_gap(
        &pend,
        &pend.defaults(),
        &Pendulum::new(),
        &Pendulum::DEFAULTS,
        &xs,
        &[0.7],
    );
    assert!(gap < 1e-14, "pendulum {gap:e}");
    let cart = FeatureModel::new(
        CartPole::new(),
        &CartPole::DEFAULTS,
        &[0, 1, 2, 8],
        CartPoleFeatures(Family::Distance),
    );
    let xs = [vec![0.3, -1.2, 0.4, 2.0], vec![-1.0, 2.9, 0.4, -0.3]];
    let gap = cost_gap(
        &cart,
        &cart.defaults(),
        &CartPole::new(),
        &CartPole::DEFAULTS,
        &xs,
        &[1.5],
    );
    assert!(gap < 1e-14, "cart-pole {gap:e}");
    let arm = UrdfArm::three_link_default();
    let mut kept: Vec<usize> = (0..6).collect();
    kept.push(13);
    let fa = FeatureModel::new(
        arm.clone(),
        arm.defaults(),
        &kept,
        ArmFeatures {
            family: ArmFamily::Common(Family::Distance),
            joints: 3,
        },
    );
    let xs = [vec![0.3, -1.2, 0.4, 2.0, 0.1, -0.5]];
    let gap = cost_gap(
        &fa,
        &fa.defaults(),
        &arm,
        arm.defaults(),
        &xs,
        &[1.5, -0.5, 0.2],
    );
    assert!(gap < 1e-14, "arm {gap:e}");
    let quad = FeatureModel::new(
        Quadrotor::new(),
        &Quadrotor::DEFAULTS,
        &[0, 1, 2, 3, 4, 5, 11],
        QuadrotorFeatures::new(Family::Distance),
    );
    let xs = [rigid([1.0, -2.0, 3.0], 0.7), rigid([-8.0, -6.0, 9.0], 2.5)];
    let u = [2.0, 2.5, 3.0, 1.5];
    let gap = cost_gap(
        &quad,
        &quad.defaults(),
        &Quadrotor::new(),
        &Quadrotor::DEFAULTS,
        &xs,
        &u,
    );
    assert!(gap < 1e-14, "quadrotor {gap:e}");
    let rocket = FeatureModel::new(
        Rocket::new(),
        &Rocket::DEFAULTS,
        &[0, 1, 2, 3, 4, 11],
        RocketFeatures(Family::Distance),
    );
    let gap = cost_gap(
        &rocket,
        &rocket.defaults(),
        &Rocket::new(),
        &Rocket::DEFAULTS,
        &xs,
        &u[..3],
    );
    assert!(gap < 1e-14, "rocket {gap:e}");
    // Names: kept physical parameters, then w_*, then wf_*.
    assert_eq!(
        Model::info(&rocket).params,
        [
            "Jx",
            "Jy",
            "Jz",
            "mass",
            "l",
            "g",
            "w_r_sq",
            "w_v_sq",
            "w_tilt",
            "w_side_sq",
            "w_w_sq",
            "w_u_sq",
            "wf_r_sq",
            "wf_v_sq",
            "wf_tilt",
            "wf_w_sq"
        ]
    );
    // The map back fills the dropped cost weights with their defaults.
    let mut theta = rocket.defaults();
    theta[3] = 2.0;
    let base = rocket.param_map().base(&theta);
    assert_eq!(base.len(), 12);
    assert_eq!((base[3], base[7], base[11]), (2.0, 50.0, 10.0));
}

/// Solves `model` at θ `p` (Euler, dt 0.1) from `x0` over `horizon` steps.
fn optimum(model: &dyn DynModel, p: &[f64], x0: &[f64], horizon: usize) -> oclab_oc::Solution {
    let problem = Problem::new(
        model,
        Discretization::euler(0.1),
        p.to_vec(),
        x0.to_vec(),
        horizon,
    )
    .unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    assert!(sol.pmp_residual <= 1e-9);
    sol
}

fn control_gap(a: &oclab_oc::Solution, b: &oclab_oc::Solution) -> f64 {
    a.traj
        .u
        .iter()
        .zip(&b.traj.u)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max)
}

#[test]
fn poly_features_expanding_the_distance_cost_have_the_same_optimum() {
    // Pendulum: wq (q − π)² = wq q² − 2π wq q + wq π², so poly weights
    // [wq, −2π wq, wdq, wu] give the same optimum, the cost lower by T·wq·π².
    let (wq, wdq, wu) = (10.0, 1.0, 0.001);
    let mut p = Pendulum::DEFAULTS;
    p[2] = 0.05;
    let base = optimum(&Pendulum::new(), &p, &[0.0, 0.0], 20);
    let poly = FeatureModel::new(
        Pendulum::new(),
        &p,
        &[0, 1, 2, 6],
        PendulumFeatures(Family::Poly),
    );
    let theta = [p[0], p[1], p[2], p[6], wq, -2.0 * PI * wq, wdq, wu, wq, wdq];
    let sol = optimum(&poly, &theta, &[0.0, 0.0], 20);
    let offset = 20.0 * wq * PI * PI;
    let (du, dc) = (control_gap(&base, &sol), base.cost - sol.cost - offset);
    eprintln!("pendulum poly vs distance optimum: max |Δu| {du:.1e}, cost gap − T·wq·π² {dc:.1e}");
    assert!(du < 1e-7 && dc.abs() < 1e-8 * offset, "{du:e} {dc:e}");
    // Cart-pole: the poly defaults are that expansion of the environment's weights.
    let cart = FeatureModel::new(
        CartPole::new(),
        &CartPole::DEFAULTS,
        &[0, 1, 2, 8],
        CartPoleFeatures(Family::Poly),
    );
    let x0 = [0.0, 0.5, 0.0, 0.0];
    let base = optimum(&CartPole::new(), &CartPole::DEFAULTS, &x0, 30);
    let sol = optimum(&cart, &cart.defaults(), &x0, 30);
    let offset = 30.0 * 6.0 * PI * PI;
    let (du, dc) = (control_gap(&base, &sol), base.cost - sol.cost - offset);
    eprintln!("cart-pole poly vs distance optimum: max |Δu| {du:.1e}, cost gap − T·wq·π² {dc:.1e}");
    assert!(du < 1e-6 && dc.abs() < 1e-8 * offset, "{du:e} {dc:e}");
}

/// A derivative-check case: name, model, x, u, θ.
type Case = (
    &'static str,
    Box<dyn DynModel>,
    Vec<f64>,
    Vec<f64>,
    Vec<f64>,
);

#[test]
fn feature_model_derivatives_match_finite_differences() {
    let lam = |n: usize| -> Vec<f64> { (0..n).map(|i| 0.5 * ((i + 2) as f64).cos()).collect() };
    let mut cases: Vec<Case> = Vec::new();
    let pend = FeatureModel::new(
        Pendulum::new(),
        &Pendulum::DEFAULTS,
        &[0, 1, 2, 6],
        PendulumFeatures(Family::Poly),
    );
    let theta = pend.defaults();
    cases.push((
        "pendulum poly",
        Box::new(pend),
        vec![0.7, -1.1],
        vec![0.8],
        theta,
    ));
    let arm = UrdfArm::three_link_default();
    let mut kept: Vec<usize> = (0..6).collect();
    kept.push(13);
    let mut base_p = arm.defaults().to_vec();
    base_p[13] = 10.0;
    let fa = FeatureModel::new(
        arm.clone(),
        &base_p,
        &kept,
        ArmFeatures {
            family: ArmFamily::Common(Family::Poly),
            joints: 3,
        },
    );
    let theta = fa.defaults();
    cases.push((
        "arm poly",
        Box::new(fa),
        vec![0.3, -0.7, 1.1, 0.4, -0.2, 0.6],
        vec![0.5, -0.3, 0.2],
        theta,
    ));
    let quad = FeatureModel::new(
        Quadrotor::new(),
        &Quadrotor::DEFAULTS,
        &[0, 1, 2, 3, 4, 5, 11],
        QuadrotorFeatures::new(Family::Poly),
    );
    let theta = quad.defaults();
    cases.push((
        "quadrotor poly",
        Box::new(quad),
        rigid([0.3, -0.2, 1.1], 0.9),
        vec![2.1, 3.0, 2.4, 2.7],
        theta,
    ));
    let rocket = FeatureModel::new(
        Rocket::new(),
        &Rocket::DEFAULTS,
        &[0, 1, 2, 3, 4, 11],
        RocketFeatures(Family::Distance),
    );
    let theta = rocket.defaults();
    cases.push((
        "rocket distance",
        Box::new(rocket),
        rigid([4.0, -2.0, 1.5], 0.8),
        vec![9.5, 0.8, -0.6],
        theta,
    ));
    for (name, model, x, u, p) in &cases {
        for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
            for (block, err) in finite_diff::derivatives(
                model.as_ref(),
                &disc,
                Stage::default(),
                x,
                u,
                p,
                &lam(x.len()),
            ) {
                assert!(err <= 1e-6, "{name} {:?} {block}: {err:e}", disc.integrator);
            }
        }
        eprintln!("{name}: every derivative block within 1e-6 of finite differences");
    }
}
