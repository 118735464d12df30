//! Tests of the environments' `neural_cost` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::kit::neural_cost::*;
use oclab_envs::{Pendulum, UrdfArm};
use oclab_oc::finite_diff;
use oclab_oc::{DdpOptions, Discretization, DynModel, Problem};
use oclab_oc::{Model, Stage};

/// Deterministic, not-too-small network weights.
fn weights(model: &NeuralCostModel<impl Model>) -> Vec<f64> {
    let k = model.param_map().kept.len();
    let mut theta = model.defaults();
    let r = theta.len();
    for (i, t) in theta[k..r - 1].iter_mut().enumerate() {
        *t = 0.8 * ((i as f64) * 1.7 + 0.3).sin();
    }
    theta
}

#[test]
fn the_network_and_its_derivatives_are_exact() {
    let arm = UrdfArm::two_link_default();
    let mut kept: Vec<usize> = (0..4).collect();
    kept.push(9);
    let model = NeuralCostModel::new(arm.clone(), arm.defaults(), &kept);
    let theta = weights(&model);
    assert_eq!(Model::info(&model).r(), 5 + 16 + 4 + 4 + 2);
    assert_eq!(Model::info(&model).params[5], "nn_w1_0_0");
    assert_eq!(Model::info(&model).params[6], "nn_w1_0_1");
    // V by hand at one state.
    let x = [0.3, -0.7, 1.1, 0.4];
    let net = &theta[5..];
    let mut v = net[24];
    for i in 0..4 {
        let a: f64 = net[16 + i] + (0..4).map(|j| net[i * 4 + j] * x[j]).sum::<f64>();
        v += net[20 + i] * a.tanh();
    }
    let u = [0.5, -0.3];
    let c = Model::stage_cost(&model, Stage::default(), &x, &u, &theta);
    assert!((c - v - CONTROL_WEIGHT * 0.34).abs() < 1e-14, "{c} vs {v}");
    assert!((Model::final_cost(&model, &x, &theta) - v).abs() < 1e-14);
    // Every derivative block (cost, dynamics, θ-blocks) against finite differences.
    let lam = [0.4, -0.2, 0.3, 0.1];
    for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
        for (block, err) in
            finite_diff::derivatives(&model, &disc, Stage::default(), &x, &u, &theta, &lam)
        {
            assert!(err <= 1e-6, "{:?} {block}: {err:e}", disc.integrator);
        }
    }
    let help = model.network_specs();
    assert_eq!(help.len(), 26);
    assert!(
        help[0].2.contains("from q1 to hidden unit 0"),
        "{:?}",
        help[0]
    );
}

#[test]
fn a_random_network_objective_is_solved_to_a_pmp_certificate() {
    let pend = Pendulum::new();
    let model = NeuralCostModel::new(pend, &Pendulum::DEFAULTS, &[0, 1, 2, 6]);
    let theta = weights(&model);
    let problem = Problem::new(
        &model as &dyn DynModel,
        Discretization::euler(0.1),
        theta,
        vec![0.0, 0.0],
        20,
    )
    .unwrap();
    let sol = oclab_oc::solve(&problem, None, &DdpOptions::default()).unwrap();
    assert!(sol.pmp_residual <= 1e-9);
}
