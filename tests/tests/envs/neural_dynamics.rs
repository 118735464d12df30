//! Tests of the environments' `neural_dynamics` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::kit::neural_dynamics::*;
use oclab_envs::Pendulum;
use oclab_oc::finite_diff;
use oclab_oc::Discretization;
use oclab_oc::{Model, Stage};

#[test]
fn the_network_is_the_step_and_its_derivatives_are_exact() {
    let model = NeuralDynamicsModel::new(Pendulum::new());
    let r0 = Pendulum::DEFAULTS.len();
    // n = 2, m = 1: hidden 6, 6·3 + 6 + 2·6 + 2 = 38 network parameters.
    assert_eq!(Model::info(&model).r(), r0 + 38);
    assert_eq!(Model::info(&model).params[r0], "nd_w1_0_0");
    let mut theta = Pendulum::DEFAULTS.to_vec();
    theta.extend((0..38).map(|i| 0.7 * ((i as f64) * 1.3 + 0.2).sin()));
    let (x, u) = ([0.4, -0.9], [1.5]);
    // The step by hand, the same under Euler and RK4.
    let net = &theta[r0..];
    let input = [x[0], x[1], u[0]];
    let z: Vec<f64> = (0..6)
        .map(|i| (net[18 + i] + (0..3).map(|j| net[i * 3 + j] * input[j]).sum::<f64>()).tanh())
        .collect();
    let expect: Vec<f64> = (0..2)
        .map(|i| net[36 + i] + (0..6).map(|j| net[24 + i * 6 + j] * z[j]).sum::<f64>())
        .collect();
    for disc in [Discretization::euler(0.1), Discretization::rk4(0.05)] {
        let next = oclab_oc::discretize::step(&model, &disc, Stage::default(), &x, &u, &theta);
        for i in 0..2 {
            assert!(
                (next[i] - expect[i]).abs() < 1e-14,
                "{next:?} vs {expect:?}"
            );
        }
        let lam = [0.3, -0.6];
        for (block, err) in
            finite_diff::derivatives(&model, &disc, Stage::default(), &x, &u, &theta, &lam)
        {
            assert!(err <= 1e-6, "{block}: {err:e}");
        }
    }
    // The cost is the pendulum's.
    let c = Model::stage_cost(&model, Stage::default(), &x, &u, &theta);
    assert_eq!(
        c,
        Model::stage_cost(
            &Pendulum::new(),
            Stage::default(),
            &x,
            &u,
            &Pendulum::DEFAULTS
        )
    );
    assert_eq!(model.network_specs().len(), 38);
    assert!(model.network_specs()[0]
        .1
        .contains("from q to hidden unit 0"));
}
