//! Tests of the environments' `cartpole` code (moved from `plugins/envs`, whose crates build no test binary).

use oclab_envs::cartpole::model::*;
use oclab_oc::{Discretization, DynModel};
use oclab_oc::{Model, Stage};

/// Largest `|E(x_k) − E(x_0)| / (mp g l)` over `steps` RK4 steps of `dt` without input.
fn drift(p: &[f64], x0: &[f64], dt: f64, steps: usize) -> f64 {
    let model = CartPole::new();
    let disc = Discretization::rk4(dt);
    let e0 = CartPole::energy(x0, p);
    let mut x = x0.to_vec();
    let mut worst = 0.0_f64;
    for _ in 0..steps {
        x = model
            .step(&disc, Stage::default(), &x, &[0.0], p)
            .as_slice()
            .to_vec();
        worst = worst.max((CartPole::energy(&x, p) - e0).abs());
    }
    worst / (p[1] * p[8] * p[2])
}

#[test]
fn cartpole_conserves_energy_without_input_under_rk4() {
    let p = CartPole::DEFAULTS;
    let x0 = [0.0, 2.0, 0.3, -1.5];
    let coarse = drift(&p, &x0, 0.01, 1000);
    let fine = drift(&p, &x0, 0.005, 2000);
    eprintln!(
        "cart-pole energy drift / (mp g l) over 10 s: dt 0.01 {coarse:.2e}, dt 0.005 {fine:.2e}, ratio {:.1}",
        coarse / fine
    );
    // Measured 2.3e-6 (dt 0.01) and 8.1e-8 (dt 0.005).
    assert!(coarse < 5e-6, "drift {coarse:e}");
    assert!(coarse / fine > 12.0, "ratio {}", coarse / fine);
    // With a force the energy changes at rate ∇E·f = u ẋ (a central difference of E
    // along the model's vector field).
    let u = 1.7;
    let mut f = [0.0; 4];
    Model::dynamics(&CartPole::new(), Stage::default(), &x0, &[u], &p, &mut f);
    let h = 1e-6;
    let along = |s: f64| -> Vec<f64> { x0.iter().zip(&f).map(|(a, b)| a + s * b).collect() };
    let rate = (CartPole::energy(&along(h), &p) - CartPole::energy(&along(-h), &p)) / (2.0 * h);
    assert!(
        (rate - u * x0[2]).abs() < 1e-7,
        "dE/dt {rate} vs u ẋ {}",
        u * x0[2]
    );
}
