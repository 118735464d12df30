//! The PDP method plugins end to end (`run_manifest` on small tasks): the update pdp.ioc takes
//! is the exact gradient of the loss it reports (central differences through whole runs),
//! pdp.sysid identifies the cart-pole to machine precision, pdp.control's per-step plan reaches
//! the DDP optimum, and a forward solve that fails inside learning fails the run at its
//! iteration with its history kept.

use super::harness::{run_with, run_with_jobs, Ran};
use oclab_core::store::RunStatus;
use oclab_core::Registry;

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    oclab_example_plugin::register(&mut registry);
    registry
}

/// The pendulum imitation task with `learn = [wq, wdq, l]` (cost and dynamics), two
/// demonstrations, and pdp.ioc from the explicit `theta` for `iterations` steps of size `lr`.
fn pendulum_ioc(theta: &[f64], iterations: usize, lr: f64) -> String {
    pendulum_imitation("pdp.ioc", theta, iterations, lr)
}

/// [`pendulum_ioc`] with any imitation method of pdp.ioc's settings.
fn pendulum_imitation(method: &str, theta: &[f64], iterations: usize, lr: f64) -> String {
    format!(
        r#"name = "pdp-ioc-test"
seeds = [0]
[[env]]
name = "pendulum"
horizon = 10
dt = 0.1
learn = ["wq", "wdq", "l"]
x0 = [[0.0, 0.0], [0.5, 0.0]]
[env.data]
source = "optimal"
[[method]]
name = "{method}"
settings = {{ init = "explicit", init_values = {theta:?}, iterations = {iterations}, lr = {lr:e}, gradient = "sum", tolerance = 1e-11 }}
"#
    )
}

#[test]
fn the_dense_kkt_baseline_takes_pdp_ioc_s_steps() {
    // Same loop, backward pass by one dense KKT solve instead of the Riccati sweep: the θ path
    // must agree to rounding, step after step (at a rate that keeps the rod's length positive:
    // 1e-3 drove it to −21 by the third step, and a run may not end on a negative length).
    let theta = [8.0, 1.5, 1.2];
    let registry = registry();
    let pdp = run_with(
        &registry,
        &pendulum_imitation("pdp.ioc", &theta, 5, 1e-5),
        false,
    );
    let kkt = run_with(
        &registry,
        &pendulum_imitation("baseline.diff_mpc", &theta, 5, 1e-5),
        false,
    );
    for name in ["theta/wq", "theta/wdq", "theta/l", "loss"] {
        let (a, b) = (
            pdp.series("pdp.ioc", name),
            kkt.series("baseline.diff_mpc", name),
        );
        assert_eq!(a.len(), 6, "{name}");
        assert_eq!(a.len(), b.len(), "{name}");
        for ((k, x), (_, y)) in a.iter().zip(&b) {
            let rel = (x - y).abs() / x.abs().max(1e-12);
            assert!(rel <= 1e-10, "{name} at {k}: {x} vs {y}");
        }
        if name == "theta/wq" {
            assert_ne!(a[0].1, a[5].1, "θ moved");
        }
    }
    assert!(kkt
        .series("baseline.diff_mpc", "time/backward_ms")
        .iter()
        .all(|r| r.1 > 0.0));
}

#[test]
fn demonstrations_solved_in_parallel_leave_the_run_unchanged() {
    // One run with `--jobs 2` gets both threads, and pdp.ioc solves its two demonstrations
    // in parallel; they are combined in their order, so every logged value is the same.
    let text = pendulum_ioc(&[8.0, 1.5, 1.2], 6, 1e-4);
    let one = run_with_jobs(&registry(), &text, 1);
    let two = run_with_jobs(&registry(), &text, 2);
    for name in ["loss", "theta/wq", "theta/wdq", "theta/l", "grad_norm"] {
        let (a, b) = (one.series("pdp.ioc", name), two.series("pdp.ioc", name));
        assert_eq!(a.len(), 7, "{name}");
        assert_eq!(a, b, "{name}");
    }
}

#[test]
fn pdp_ioc_steps_along_the_exact_gradient_of_its_loss() {
    let registry = registry();
    let theta = [8.0, 1.5, 1.2];
    let lr = 1e-3;
    // One gradient-descent step: θ_1 = θ_0 − lr·g, so g = (θ_0 − θ_1)/lr.
    let ran = run_with(&registry, &pendulum_ioc(&theta, 1, lr), false);
    let names = ["wq", "wdq", "l"];
    let gradient: Vec<f64> = names
        .iter()
        .zip(theta)
        .map(|(name, t0)| {
            let s = ran.series("pdp.ioc", &format!("theta/{name}"));
            assert_eq!(s[0].1, t0, "{name} starts where asked");
            (t0 - s[1].1) / lr
        })
        .collect();
    // The reported loss is the mean over the two demonstrations; `gradient = "sum"` is the
    // gradient of their sum.
    let total = |theta: &[f64]| -> f64 {
        let ran: Ran = run_with(&registry, &pendulum_ioc(theta, 0, lr), false);
        2.0 * ran.series("pdp.ioc", "loss")[0].1
    };
    let h = 1e-5;
    for (j, name) in names.iter().enumerate() {
        let (mut up, mut down) = (theta, theta);
        up[j] += h;
        down[j] -= h;
        let fd = (total(&up) - total(&down)) / (2.0 * h);
        let rel = (gradient[j] - fd).abs() / fd.abs().max(1e-8);
        println!(
            "∂L/∂{name}: update {:.9e}, central {fd:.9e}, rel {rel:.1e}",
            gradient[j]
        );
        assert!(
            rel < 1e-5,
            "∂L/∂{name}: {} vs {fd} (rel {rel:e})",
            gradient[j]
        );
    }
}

#[test]
fn pdp_sysid_identifies_the_cartpole_to_machine_precision() {
    // The set-up of experiments/pdp/cartpole_sysid.toml with three fixed initial states, seed 0,
    // 1500 iterations.
    let ran = run_with(
        &registry(),
        r#"name = "pdp-sysid-test"
seeds = [0]
[[env]]
name = "cartpole"
params = { mc = 1.0, mp = 1.0, l = 1.0 }
learn = ["mc", "mp", "l"]
dt = 0.05
horizon = 20
[env.data]
source = "random_inputs"
inputs = [-10.0, 10.0]
x0 = [[0.9417, -1.3966, -0.6797, 0.3705], [-1.0163, -0.0721, 0.1792, -0.8311], [-1.309, 0.1939, 0.9932, -0.647]]
[[method]]
name = "pdp.sysid"
settings = { lr = 1e-3, iterations = 1500, init_width = 1.0 }
"#,
        false,
    );
    let (first, last) = ran.first_last("pdp.sysid", "loss");
    let error = ran.series("pdp.sysid", "final/theta_error")[0].1;
    println!("pdp.sysid cart-pole: loss {first:e} -> {last:e}, relative θ error {error:e}");
    assert!(first > 1.0, "the start is off the truth: {first}");
    assert!(last < 1e-12, "loss {last:e}");
    assert!(error < 1e-6, "θ error {error:e}");
    ran.assert_trajectories("pdp.sysid", 3);
}

#[test]
fn pdp_sysid_learns_a_neural_dynamics_model_from_the_physical_system_s_data() {
    // Thesis Fig. 3.3d in small: the pendulum's dynamics replaced by a (n+m)–2(n+m)–n network
    // (`dynamics = "neural"`), trained by PDP on rollouts of the physical pendulum (`expert`).
    let text = r#"name = "pdp-neural-sysid-test"
seeds = [0]
[[env]]
name = "pendulum"
options = { dynamics = "neural" }
learn = ["nd_*"]
dt = 0.05
horizon = 10
[env.data]
source = "random_inputs"
inputs = [-2.0, 2.0]
x0 = [[0.5, -0.3]]
expert = { dynamics = "physical" }
[[method]]
name = "pdp.sysid"
settings = { lr = 1e-3, iterations = 300, init = "normal", init_width = 0.3 }
"#;
    let ran = run_with(&registry(), text, false);
    // The data are the physical pendulum's rollout under the recorded inputs.
    let env = &ran.manifest.runs[0].env;
    assert_eq!(env.learn.len(), 38);
    let demo = &oclab_core::data::generate(env, 0).unwrap()[0];
    let pendulum = oclab_envs::Pendulum::new();
    let problem = oclab_oc::Problem::new(
        &pendulum,
        oclab_oc::Discretization::euler(0.05),
        oclab_envs::Pendulum::DEFAULTS.to_vec(),
        vec![0.5, -0.3],
        10,
    )
    .unwrap();
    let physical = problem.rollout(&demo.traj.u).unwrap();
    for (a, b) in demo.traj.x.iter().zip(&physical.x) {
        assert!((a - b).amax() < 1e-14, "{a} vs {b}");
    }
    let (first, last) = ran.first_last("pdp.sysid", "loss");
    println!("pdp.sysid neural pendulum: loss {first:e} -> {last:e}");
    assert!(last < 0.1 * first, "{first} -> {last}");
}

/// pdp.control with one control per step on the example point mass (a convex LQ problem)
/// from x0 = [1, 0], by plain gradient descent at `lr` for `iterations`; `options` are the
/// environment's.
fn point_mass_plan(lr: f64, iterations: usize, options: &str) -> String {
    format!(
        r#"name = "pdp-control-test"
seeds = [0]
[[env]]
name = "example.point_mass"
horizon = 20
dt = 0.1
x0 = [1.0, 0.0]
options = {{ {options} }}
[[method]]
name = "pdp.control"
settings = {{ policy = "per_step", lr = {lr:e}, iterations = {iterations}, init_std = 1.0 }}
"#
    )
}

#[test]
fn pdp_control_per_step_plan_reaches_the_ddp_optimum() {
    // One control per step is the OC problem itself; on a convex problem gradient descent
    // must end at the solver's optimum (logged by the method as oc_optimum).
    // With `switch = 10` the weight on x² changes at stage 10 (a stage-varying model): the
    // optimum is another, and gradient descent through the stage-indexed derivatives reaches it.
    let mut optima = vec![];
    for options in ["", "switch = 10"] {
        let ran = run_with(&registry(), &point_mass_plan(0.3, 2000, options), false);
        let (first, last) = ran.first_last("pdp.control", "loss");
        let optimum = ran.series("pdp.control", "oc_optimum")[0].1;
        let gap = ran.series("pdp.control", "optimality_gap")[0].1;
        println!(
            "pdp.control per_step ({options}): loss {first:.6} -> {last:.9}, optimum {optimum:.9}, gap {gap:e}"
        );
        assert!(
            first > 1.5 * optimum,
            "the start is far from optimal: {first} vs {optimum}"
        );
        assert!(gap >= -1e-12, "no plan beats the optimum: gap {gap:e}");
        assert!(gap < 1e-9, "gap {gap:e}");
        optima.push(optimum);
    }
    // wx_late = 0.1 < wx = 1: the late stages cost less.
    assert!(optima[1] < optima[0] - 0.01, "{optima:?}");
}

#[test]
fn pdp_control_started_at_the_optimum_has_the_optimal_cost_and_a_vanishing_gradient() {
    // `init = "optimum"` with no noise plays the DDP optimum of the (non-convex) pendulum
    // swing-up: its cost is the optimum's, and the plan's gradient, ∂H_t/∂u_t by PMP, is ≈ 0.
    // A Lagrange plan of degree T passes through every step, so it plays the optimum too. A
    // feedback policy cannot start from a plan: that run fails and says why.
    let plan = |label: &str, settings: &str| {
        format!(
            "[[method]]\nname = \"pdp.control\"\nlabel = \"{label}\"\nsettings = {{ init = \"optimum\", init_std = 0.0, iterations = 3, lr = 1e-4, {settings} }}\n"
        )
    };
    let text = format!(
        "name = \"pdp-control-optimum-test\"\nseeds = [0]\n[[env]]\nname = \"pendulum\"\nhorizon = 20\ndt = 0.1\nx0 = [0.0, 0.0]\n{}{}{}",
        plan("per_step", "policy = \"per_step\""),
        plan("lagrange", "policy = \"lagrange\", degree = 20"),
        plan("mlp", "policy = \"mlp\""),
    );
    let ran = run_with(&registry(), &text, true);
    for label in ["per_step", "lagrange"] {
        let loss = ran.series(label, "loss")[0].1;
        let optimum = ran.series(label, "oc_optimum")[0].1;
        let grad = ran.series(label, "grad_norm")[0].1;
        println!("{label}: loss {loss:.12} optimum {optimum:.12} |grad| {grad:e}");
        assert!(
            ((loss - optimum) / optimum).abs() < 1e-12,
            "{label}: {loss} vs {optimum}"
        );
        assert!(grad < 1e-6, "{label}: gradient {grad:e} at the optimum");
    }
    let run = ran.store.find_run(&ran.key("mlp")).unwrap();
    assert_eq!(run.status, RunStatus::Failed);
    let error = run.error.unwrap_or_default();
    assert!(error.contains("needs an open-loop plan"), "{error}");
}

#[test]
fn many_learned_values_are_logged_at_the_iterate_steps_only() {
    // A per-step plan over 40 steps has 40 entries (> THETA_LOGGED_EVERY_ITERATION): they are
    // logged at every `iterate_every`-th iteration and the last, the loss at every one.
    let text = r#"name = "pdp-theta-log-test"
seeds = [0]
iterate_every = 5
[[env]]
name = "example.point_mass"
horizon = 40
dt = 0.1
x0 = [1.0, 0.0]
[[method]]
name = "pdp.control"
settings = { policy = "per_step", lr = 0.1, iterations = 12 }
"#;
    let ran = run_with(&registry(), text, false);
    const { assert!(40 > oclab_methods::learning::THETA_LOGGED_EVERY_ITERATION) };
    let steps = |name: &str| -> Vec<u64> {
        ran.series("pdp.control", name)
            .iter()
            .map(|(k, _)| *k)
            .collect()
    };
    assert_eq!(steps("loss"), (0..=12).collect::<Vec<u64>>());
    assert_eq!(steps("theta/p0"), vec![0, 5, 10, 12]);
    assert_eq!(steps("theta/p39"), vec![0, 5, 10, 12]);
}

/// The iteration a failed run's error names (`iteration K: …`).
fn failed_iteration(ran: &Ran, label: &str) -> usize {
    let run = ran.store.find_run(&ran.key(label)).unwrap();
    assert_eq!(run.status, RunStatus::Failed);
    let error = run.error.unwrap_or_default();
    println!("failed run: {error}");
    error
        .strip_prefix("iteration ")
        .and_then(|rest| rest.split(':').next())
        .and_then(|k| k.parse().ok())
        .unwrap_or_else(|| panic!("no iteration in `{error}`"))
}

#[test]
fn a_failing_forward_solve_fails_the_run_at_its_iteration_and_keeps_the_history() {
    // From wq = 12 a unit step overshoots to a negative weight on (q − π)²: a cost unbounded
    // below, which the forward solve cannot converge on.
    let text = r#"name = "pdp-fail-test"
seeds = [0]
[[env]]
name = "pendulum"
horizon = 10
dt = 0.1
learn = ["wq"]
x0 = [[0.0, 0.0], [0.5, 0.0]]
[env.data]
source = "optimal"
[[method]]
name = "pdp.ioc"
settings = { init = "explicit", init_values = [12.0], iterations = 20, lr = 1.0, gradient = "sum" }
"#;
    let ran = run_with(&registry(), text, true);
    let k = failed_iteration(&ran, "pdp.ioc");
    assert_eq!(k, 1);
    let error = ran
        .store
        .find_run(&ran.key("pdp.ioc"))
        .unwrap()
        .error
        .unwrap();
    assert!(
        error.contains("forward solve of demonstration 0"),
        "{error}"
    );
    let losses = ran.series("pdp.ioc", "loss");
    assert_eq!(
        losses.len(),
        k,
        "the iterations before the failure are kept"
    );
    assert!(ran.series("pdp.ioc", "theta/wq")[0].1 == 12.0);
}

#[test]
fn a_diverging_loss_fails_the_run_instead_of_logging_nan() {
    // Gradient descent at lr 1 on the point-mass plan is unstable: the loss blows up.
    let ran = run_with(&registry(), &point_mass_plan(1.0, 2000, ""), true);
    let k = failed_iteration(&ran, "pdp.control");
    let losses = ran.series("pdp.control", "loss");
    assert!(k > 1 && k < 2000, "{k}");
    assert_eq!(
        losses.len(),
        k,
        "every finite loss before the failure is kept"
    );
    assert!(losses.iter().all(|(_, l)| l.is_finite()));
}

#[test]
fn a_forward_solve_that_fails_from_its_warm_start_is_retried_from_the_cold_start() {
    // Seed 2 of experiments/pdp/quadrotor_imitation.toml: from a 0.077 m arm the first
    // gradient step (|g| ≈ 8400, lr 3e-4) makes it 2.58 m; DDP fails from the last optimum
    // and from its first-order prediction there, but converges from hover (14 iterations).
    let o = 0.677039323567403;
    let theta = [o, o, o, o, o - 0.6, o, o, o + 4.0, o];
    let text = format!(
        r#"name = "pdp-restart-test"
seeds = [0]
[[env]]
name = "quadrotor"
horizon = 50
dt = 0.1
learn = ["Jx", "Jy", "Jz", "mass", "l", "wr", "wv", "wq", "ww"]
x0 = [[-8.0, -6.0, 9.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [8.0, 6.0, 9.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
[env.data]
source = "optimal"
[[method]]
name = "pdp.ioc"
settings = {{ init = "explicit", init_values = {theta:?}, iterations = 2, lr = 3e-4 }}
"#
    );
    let ran = run_with(&registry(), &text, false);
    let l = ran.series("pdp.ioc", "theta/l");
    assert!(
        l[0].1 < 0.1 && l[1].1 > 2.0,
        "the step is the large one: {l:?}"
    );
    assert_eq!(ran.series("pdp.ioc", "loss").len(), 3);
    // Iteration 0 solves from the cold start (no restart); iteration 1 restarts at least the
    // demonstration that fails from its warm start.
    let restarts = ran.series("pdp.ioc", "forward_restarts");
    assert_eq!(restarts[0].1, 0.0, "{restarts:?}");
    assert!(restarts[1].1 >= 1.0, "{restarts:?}");
}

#[test]
fn the_warm_start_prediction_error_is_second_order_in_the_parameter_step() {
    // On one branch of optima the next optimum is u + (∂u/∂θ)Δθ + O(‖Δθ‖²): halving the
    // learning rate (the step) quarters the logged prediction error of iteration 1.
    let registry = registry();
    let error_at = |lr: f64| {
        let ran = run_with(&registry, &pendulum_ioc(&[8.0, 1.5, 1.2], 1, lr), false);
        let e = ran.series("pdp.ioc", "forward_prediction_error");
        assert_eq!(
            e.len(),
            1,
            "logged from iteration 1 (a warm start) only: {e:?}"
        );
        assert_eq!(e[0].0, 1);
        e[0].1
    };
    let (full, half) = (error_at(2e-5), error_at(1e-5));
    println!(
        "prediction error: lr 2e-5 {full:e}, lr 1e-5 {half:e}, ratio {}",
        full / half
    );
    assert!(full > 0.0 && full < 1e-2, "{full:e}");
    assert!((full / half - 4.0).abs() < 0.4, "ratio {}", full / half);
}

#[test]
fn a_closed_form_learner_runs_on_the_learning_loop_and_stops_when_it_has_converged() {
    // example.gauss_newton_sysid (the example plugin's learner) steps by linear solves, not by
    // gradients, and ends the loop itself: m enters the Euler step as u/m, so Gauss–Newton
    // converges quadratically from m = 1.5 to m = 1, far before its 50-iteration cap.
    let text = r#"name = "gauss-newton-test"
seeds = [0]
[[env]]
name = "example.point_mass"
horizon = 20
dt = 0.1
learn = ["m"]
[env.data]
source = "random_inputs"
inputs = [-2.0, 2.0]
x0 = { normal = 1.0, count = 2 }
[[method]]
name = "example.gauss_newton_sysid"
"#;
    let ran = run_with(&registry(), text, false);
    let loss = ran.series("example.gauss_newton_sysid", "loss");
    let m = ran.series("example.gauss_newton_sysid", "theta/m");
    println!("Gauss–Newton: loss {loss:?}\nm {m:?}");
    let run = ran
        .store
        .find_run(&ran.key("example.gauss_newton_sysid"))
        .unwrap();
    let stop = run.stop_reason.unwrap_or_default();
    assert!(
        stop.starts_with("Gauss–Newton step below tolerance"),
        "{stop}"
    );
    assert!(m.len() < 12, "{} evaluations", m.len());
    assert_eq!(m[0].1, 1.5);
    assert!((m.last().unwrap().1 - 1.0).abs() < 1e-12, "{m:?}");
    assert!(loss.last().unwrap().1 < 1e-24, "{loss:?}");
    // Quadratic convergence: each error at most a constant times the square of the last.
    let errors: Vec<f64> = m.iter().map(|(_, v)| (v - 1.0).abs()).collect();
    for w in errors.windows(2).filter(|w| w[0] > 1e-6) {
        assert!(w[1] <= 2.0 * w[0] * w[0], "{errors:?}");
    }
}

#[test]
fn a_stalled_planning_solve_fails_with_its_best_iterate_logged() {
    // Two DDP iterations do not converge the swing-up: the run fails and says so, with the
    // best iterate it reached logged as the final trajectory (the history stays as metrics).
    let text = r#"name = "stall-test"
seeds = [0]
iterate_every = 1
[[env]]
name = "pendulum"
x0 = [0.0, 0.0]
[[method]]
name = "oc.ddp"
settings = { max_iterations = 2 }
"#;
    let ran = run_with(&registry(), text, true);
    let run = ran.store.find_run(&ran.key("oc.ddp")).unwrap();
    assert_eq!(run.status, RunStatus::Failed);
    let error = run.error.unwrap_or_default();
    assert!(
        error.contains("not converged after 2 iterations")
            && error.contains("best iterate (iteration 2"),
        "{error}"
    );
    ran.assert_trajectories("oc.ddp", 1);
    let costs = ran.series("oc.ddp", "solve0/cost");
    assert_eq!(costs.len(), 3, "{costs:?}");
    assert!(costs[2].1 < costs[0].1, "{costs:?}");
}
