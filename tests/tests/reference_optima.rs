//! The solver reaches the optima IPOPT finds on the same discretized problems (Euler, dt 0.1,
//! g = 10), and certifies them with the PMP residual — also on long horizons, from every
//! system's cold start.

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

/// Checks, independently of the solver, that `sol` satisfies PMP along its own trajectory:
/// the trajectory is a rollout, and with its costates `∂H_t/∂u_t = c_u + G_tᵀλ_{t+1}` and the
/// costate equation's defect `λ_t − (c_x + F_tᵀλ_{t+1})` are small relative to the terms that
/// cancel in them. Returns the two scaled residuals.
fn pmp_residuals(problem: &Problem, sol: &oclab_oc::Solution) -> (f64, f64) {
    let (model, p, disc) = (problem.model, &problem.params, &problem.disc);
    let (x, u, lam) = (&sol.traj.x, &sol.traj.u, &sol.costate);
    let horizon = problem.horizon;
    let (mut stat, mut scale_u, mut defect, mut scale_x) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for t in 0..horizon {
        let s = disc.stage(t);
        let j = model.stage_jacobian(disc, s, x[t].as_slice(), u[t].as_slice(), p, &[]);
        // (The dual-number step may differ from the solver's f64 step in the last bit.)
        let gap = (&j.f - &x[t + 1]).amax();
        assert!(
            gap <= 1e-14 * (1.0 + x[t + 1].amax()),
            "not a rollout at stage {t}: gap {gap:e}"
        );
        let lam_next = &lam[t];
        let gl = j.fu.tr_mul(lam_next);
        stat = stat.max((&j.cu + &gl).amax());
        scale_u = scale_u.max(j.cu.amax()).max(gl.amax());
        if t > 0 {
            let fl = j.fx.tr_mul(lam_next);
            defect = defect.max((&lam[t - 1] - &j.cx - &fl).amax());
            scale_x = scale_x.max(j.cx.amax()).max(fl.amax());
        }
    }
    let fin = model.final_derivs(x[horizon].as_slice(), p, &[]);
    assert_eq!(lam[horizon - 1], fin.hx, "λ_T = ∂h/∂x_T");
    (stat / (1.0 + scale_u), defect / (1.0 + scale_x))
}

/// Every system of the thesis converges from its cold start (the one `oclab run` and
/// `oclab solve` use) to the 1e-9 PMP residual on long horizons, at its dt and at dt / 2, with
/// DDP and iLQR; the certificate is re-checked outside the solver. Before the solver's
/// costates followed the closed loop, 22 of these 40 DDP solves failed: the open-loop costate
/// recursion amplifies rounding along an upright (unstable) stretch, by ~1.3⁶⁰ on the
/// pendulum at T = 60, which left a residual floor of 1e-5 there and ~1 at T ≥ 100.
#[test]
fn cold_solves_converge_on_long_horizons_for_every_system() {
    let mut registry = oclab_core::Registry::new();
    oclab_envs::register(&mut registry);
    let mut worst = 0.0_f64;
    for name in ["pendulum", "cartpole", "arm", "quadrotor", "rocket"] {
        let env = registry.env(name).unwrap();
        let built = env
            .build(&oclab_core::Settings::defaults(&env.options()))
            .unwrap();
        let params: Vec<f64> = built.params.iter().map(|p| p.default).collect();
        for dt in [built.dt, built.dt / 2.0] {
            for horizon in [100, 400] {
                let problem = Problem::new(
                    built.model.as_ref(),
                    Discretization::euler(dt),
                    params.clone(),
                    built.x0.clone(),
                    horizon,
                )
                .unwrap();
                let guess = built.cold_start(&params, horizon);
                for hessian in [Hessian::Exact, Hessian::GaussNewton] {
                    let opts = DdpOptions {
                        hessian,
                        ..DdpOptions::default()
                    };
                    let sol = solve(&problem, guess.as_deref(), &opts).unwrap_or_else(|e| {
                        panic!("{name}, dt {dt}, T {horizon}, {hessian:?}: {e}")
                    });
                    let (stat, defect) = pmp_residuals(&problem, &sol);
                    eprintln!(
                        "{name:9} dt {dt:<5} T {horizon:3} {hessian:?}: cost {:.6}, {} iterations, residual {:.1e} (stationarity {stat:.1e}, costate defect {defect:.1e})",
                        sol.cost, sol.iterations, sol.pmp_residual
                    );
                    assert!(sol.pmp_residual <= 1e-9, "{name}, dt {dt}, T {horizon}");
                    // The solver's own number is the larger of the two, up to rounding.
                    assert!(stat.max(defect) <= 1.01 * sol.pmp_residual + 1e-15);
                    worst = worst.max(stat.max(defect));
                }
            }
        }
    }
    eprintln!("largest re-checked residual {worst:.1e}");
}

/// The pendulum from five initial states under four state weights at dt 0.1 and 0.05 (T = 40),
/// with DDP and iLQR: 80 solves, every one certified below the 1e-9 residual (before the
/// closed-loop costates, a quarter of such a sweep stopped at 5e-9 – 1e-8).
#[test]
fn pendulum_solves_from_many_states_all_reach_the_tolerance() {
    let model = Pendulum::new();
    let mut params = Pendulum::DEFAULTS.to_vec();
    let wq = DynModel::info(&model).param_index("wq").unwrap();
    let mut iterations = Vec::new();
    for x0 in [[0.0, 0.0], [1.0, 0.0], [-1.0, 0.5], [2.0, -1.0], [3.0, 0.0]] {
        for w in [1.0, 5.0, 10.0, 20.0] {
            params[wq] = w;
            for dt in [0.1, 0.05] {
                let problem = Problem::new(
                    &model,
                    Discretization::euler(dt),
                    params.clone(),
                    x0.to_vec(),
                    40,
                )
                .unwrap();
                for hessian in [Hessian::Exact, Hessian::GaussNewton] {
                    let opts = DdpOptions {
                        hessian,
                        ..DdpOptions::default()
                    };
                    let sol = solve(&problem, None, &opts)
                        .unwrap_or_else(|e| panic!("x0 {x0:?}, wq {w}, dt {dt}, {hessian:?}: {e}"));
                    let (stat, defect) = pmp_residuals(&problem, &sol);
                    assert!(stat.max(defect) <= 1e-9, "x0 {x0:?}, wq {w}, dt {dt}");
                    iterations.push(sol.iterations);
                }
            }
        }
    }
    eprintln!("iterations: {iterations:?}");
    assert_eq!(iterations.len(), 80);
}
