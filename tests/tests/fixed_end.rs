//! Fixed-end problems (`x_T = x*`): the constraint is met to its tolerance, the trajectory
//! satisfies the constrained PMP conditions, and the multipliers are the optimal cost's
//! sensitivity to the target.

use nalgebra::DVector;
use oclab_envs::Pendulum;
use oclab_oc::{
    finite_diff, solve_fixed_end, DdpOptions, Discretization, DynModel, FixedEndOptions, OcError,
    Problem,
};

fn problem(model: &Pendulum, horizon: usize) -> Problem<'_> {
    let disc = Discretization::euler(0.1);
    Problem::new(
        model,
        disc,
        Pendulum::DEFAULTS.to_vec(),
        vec![0.0, 0.0],
        horizon,
    )
    .unwrap()
}

#[test]
fn fixed_end_pendulum_meets_its_target_with_the_pmp_multipliers() {
    // Held at q = 2 (not the cost's q = π) at rest after 3 s.
    let model = Pendulum::new();
    let problem = problem(&model, 30);
    let target = [2.0, 0.0];
    let (opts, fixed) = (DdpOptions::default(), FixedEndOptions::default());
    let sol = solve_fixed_end(&problem, &target, None, &opts, &fixed).unwrap();
    let x_t = &sol.solution.traj.x[30];
    println!(
        "fixed end: x_T = {x_t:?}, residual {:.1e} after {} updates, ν = {:?}, cost {}",
        sol.constraint_residual,
        sol.updates,
        sol.multipliers.as_slice(),
        sol.cost
    );
    assert!(sol.constraint_residual <= 1e-8);
    assert!(((x_t[0] - 2.0).abs()).max(x_t[1].abs()) <= 1e-8);
    assert!(sol.solution.pmp_residual <= 1e-9);
    assert!(sol.multipliers.amax() > 1.0, "the constraint binds");
    // Constrained PMP at the end: λ_T = ∂h/∂x_T + ν.
    let fin = model.final_derivs(x_t.as_slice(), &problem.params, &[]);
    let lam_t = &sol.solution.costate[29];
    let err = (lam_t - (&fin.hx + &sol.multipliers)).amax() / lam_t.amax();
    assert!(err <= 1e-6, "λ_T − (h_x + ν): {err:e}");
}

#[test]
fn fixed_end_multipliers_are_the_optimal_cost_sensitivity() {
    let model = Pendulum::new();
    let problem = problem(&model, 30);
    let target = [2.0, 0.0];
    let (opts, fixed) = (DdpOptions::default(), FixedEndOptions::default());
    let sol = solve_fixed_end(&problem, &target, None, &opts, &fixed).unwrap();
    // ν = −∂J*/∂x*, by Richardson-extrapolated central differences through the fixed-end
    // solve. J* is read as the Lagrangian J + νᵀ(x_T − x*), which a constraint met to δ moves by
    // O(δ²) only (J alone moves by ν·δ).
    for i in 0..2 {
        let optimum = |d: f64| {
            let mut t = target;
            t[i] += d;
            let s = solve_fixed_end(&problem, &t, None, &opts, &fixed).unwrap();
            let gap = &s.solution.traj.x[30] - DVector::from_column_slice(&t);
            s.cost + s.multipliers.dot(&gap)
        };
        let fd = finite_diff::richardson(|h| (optimum(h) - optimum(-h)) / (2.0 * h), 1e-2);
        let nu = sol.multipliers[i];
        println!("ν_{i} = {nu:.8}, −∂J*/∂x*_{i} = {:.8}", -fd);
        assert!(
            (nu + fd).abs() <= 1e-5 * nu.abs().max(1.0),
            "ν_{i} {nu} vs {}",
            -fd
        );
    }
}

#[test]
fn unreachable_target_is_a_constraint_error() {
    // One Euler step from rest cannot move q: q_1 = q_0 + dt·dq_0 = 0.
    let model = Pendulum::new();
    let problem = problem(&model, 1);
    let fixed = FixedEndOptions {
        max_updates: 8,
        ..FixedEndOptions::default()
    };
    let err =
        solve_fixed_end(&problem, &[1.0, 0.0], None, &DdpOptions::default(), &fixed).unwrap_err();
    assert!(matches!(err, OcError::ConstraintLimit { .. }), "{err}");
    assert!(err.to_string().contains("unreachable"), "{err}");
    let err = solve_fixed_end(&problem, &[1.0], None, &DdpOptions::default(), &fixed).unwrap_err();
    assert!(matches!(err, OcError::Dimension { .. }), "{err}");
}
