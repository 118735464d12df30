//! Tests of the environments' `pendulum` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::pendulum::model::*;
use oclab_oc::{Discretization, DynModel};
use oclab_oc::{Model, Stage};

/// Largest `|E(x_k) − E(x_0)| / (m g l)` over `steps` RK4 steps of `dt` without input.
fn drift(p: &[f64], x0: &[f64], dt: f64, steps: usize) -> f64 {
    let model = Pendulum::new();
    let disc = Discretization::rk4(dt);
    let e0 = Pendulum::energy(x0, p);
    let mut x = x0.to_vec();
    let mut worst = 0.0_f64;
    for _ in 0..steps {
        x = model
            .step(&disc, Stage::default(), &x, &[0.0], p)
            .as_slice()
            .to_vec();
        worst = worst.max((Pendulum::energy(&x, p) - e0).abs());
    }
    worst / (p[1] * p[6] * p[0])
}

#[test]
fn undamped_pendulum_conserves_energy_under_rk4() {
    let mut p = Pendulum::DEFAULTS;
    p[2] = 0.0;
    // A large swing (amplitude ≈ 2.6 rad, period ≈ 3.4 s): 10 s with dt = 0.01.
    let x0 = [2.0, 3.0];
    let coarse = drift(&p, &x0, 0.01, 1000);
    let fine = drift(&p, &x0, 0.005, 2000);
    eprintln!(
        "pendulum energy drift / (m g l) over 10 s: dt 0.01 {coarse:.2e}, dt 0.005 {fine:.2e}, ratio {:.1}",
        coarse / fine
    );
    // Measured 3.5e-7 (dt 0.01) and 1.3e-8 (dt 0.005).
    assert!(coarse < 1e-6, "drift {coarse:e}");
    // Integrator accuracy, not a modelling error: RK4's error is at least fourth order, so
    // halving dt divides the drift by 16 or more (a modelling error would not shrink).
    assert!(coarse / fine > 12.0, "ratio {}", coarse / fine);
    // And E really is the model's: with damping it decreases, at rate −d q̇².
    let mut damped = p;
    damped[2] = 0.1;
    let mut dx = [0.0; 2];
    Model::dynamics(
        &Pendulum::new(),
        Stage::default(),
        &x0,
        &[0.0],
        &damped,
        &mut dx,
    );
    let de = damped[1] * damped[0].powi(2) / 3.0 * x0[1] * dx[1]
        + damped[1] * damped[6] * damped[0] * x0[0].sin() * dx[0];
    assert!((de + damped[2] * x0[1] * x0[1]).abs() < 1e-12, "dE/dt {de}");
}
