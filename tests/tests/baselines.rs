//! The baseline method plugins (spec §8): each runs through `run_manifest` on a small task and
//! its `loss` goes down; plus the math the baselines rest on — the inverse-KKT residual is zero
//! at the truth and its gradient exact, the supervised and BPTT gradients are exact, DMDc's
//! closed form recovers a linear system exactly, and the GPS wrapper model's derivatives are
//! exact. `oc.ilqr` logs `loss` too, for the planning leaderboard.

use super::harness::{run_with, Ran};
use nalgebra::{DMatrix, DVector};
use oclab_core::store::RunStatus;
use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, Settings};
use oclab_envs::{CartPole, Pendulum};
use oclab_methods::baselines::gps::{policy_objective, Guided};
use oclab_methods::baselines::inverse_kkt::kkt_residual;
use oclab_methods::baselines::policy_cloning::{pairs, supervised_loss};
use oclab_methods::baselines::{dmdc, nn_sysid, transitions, Activation, Net};
use oclab_oc::{
    costates, solve, DdpOptions, Discretization, DynModel, Model, ModelInfo, Problem, Scalar,
    Stage, Trajectory,
};
use std::sync::Arc;

// ---------------------------------------------------------------------------------------------
// Helpers.

/// A unit point mass `ẍ = u / m` under Euler steps: exactly linear, `x⁺ = A x + B u` with
/// `A = [[1, dt], [0, 1]]`, `B = [[0], [dt/m]]`.
struct PointMass {
    info: ModelInfo,
}

impl Model for PointMass {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        dxdt[0] = x[1];
        dxdt[1] = u[0] / p[0];
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        Model::final_cost(self, x, p) + u[0] * u[0] * 0.1
    }
    fn final_cost<D: Scalar>(&self, x: &[D], _p: &[D]) -> D {
        x[0] * x[0] + x[1] * x[1]
    }
}

struct PointMassEnv;

impl Environment for PointMassEnv {
    fn name(&self) -> &'static str {
        "test.point_mass"
    }
    fn summary(&self) -> &'static str {
        "test: a point mass on a line under Euler steps (exactly linear)"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        Ok(BuiltEnv::new(
            Arc::new(PointMass {
                info: ModelInfo::new(&["x", "v"], &["f"], &["m"]),
            }),
            vec![ParamSpec::new("m", 2.0, "mass [kg]")],
            vec![1.0, 0.0],
            10,
            0.1,
        ))
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry.add_env(PointMassEnv);
    registry
}

/// Parses and runs `text` with this file's registry; every run must finish unless `may_fail`.
fn run_text(text: &str, may_fail: bool) -> Ran {
    run_with(&registry(), text, may_fail)
}

fn report(label: &str, name: &str, (first, last): (f64, f64)) {
    println!("{label}: {name} {first:.6e} -> {last:.6e}");
}

/// Central finite difference of `f` at `x` along coordinate `i`.
fn central(f: &dyn Fn(&[f64]) -> f64, x: &[f64], i: usize, h: f64) -> f64 {
    let (mut a, mut b) = (x.to_vec(), x.to_vec());
    a[i] += h;
    b[i] -= h;
    (f(&a) - f(&b)) / (2.0 * h)
}

fn assert_close(what: &str, got: &[f64], want: &[f64], rel: f64) {
    let diff: f64 = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = want.iter().map(|b| b * b).sum::<f64>().sqrt();
    assert!(
        diff <= rel * norm.max(1e-12),
        "{what}: ‖Δ‖ = {diff:e}, ‖FD‖ = {norm:e}\n got {got:?}\nwant {want:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// Inverse KKT.

#[test]
fn inverse_kkt_runs_and_its_imitation_loss_decreases() {
    let ran = run_text(
        r#"name = "kkt"
[[env]]
name = "pendulum"
horizon = 10
dt = 0.1
learn = ["wq", "wdq"]
x0 = [[0.0, 0.0], [0.5, 0.0]]
[env.data]
source = "optimal"
[[method]]
name = "baseline.inverse_kkt"
settings = { iterations = 2000, lr = 5e-4, eval_every = 500 }
"#,
        false,
    );
    let label = "baseline.inverse_kkt";
    let loss = ran.series(label, "loss");
    assert_eq!(
        loss.iter().map(|r| r.0).collect::<Vec<_>>(),
        vec![0, 500, 1000, 1500, 2000]
    );
    let (l0, l1) = ran.first_last(label, "loss");
    let (r0, r1) = ran.first_last(label, "kkt_residual");
    report(label, "loss", (l0, l1));
    report(label, "kkt_residual", (r0, r1));
    assert!(l1 < 0.5 * l0, "imitation loss {l0:e} -> {l1:e}");
    assert!(r1 < 0.1 * r0, "KKT residual {r0:e} -> {r1:e}");
    assert_eq!(ran.series(label, "kkt_residual").len(), 2001);
    assert_eq!(ran.series(label, "time/iteration_ms").len(), 2001);
    ran.assert_trajectories(label, 2);
}

/// Cart-pole demonstrations at the true parameters with their PMP costates.
struct CartDemos {
    model: CartPole,
    disc: Discretization,
    params: Vec<f64>,
    demos: Vec<Trajectory>,
    lambdas: Vec<Vec<DVector<f64>>>,
}

fn cartpole_demos() -> CartDemos {
    let model = CartPole::new();
    let disc = Discretization::euler(0.1);
    let params = CartPole::DEFAULTS.to_vec();
    let opts = DdpOptions {
        tolerance: 1e-12,
        ..DdpOptions::default()
    };
    let (mut demos, mut lambdas) = (Vec::new(), Vec::new());
    for q0 in [0.0, 0.3] {
        let p = Problem::new(&model, disc, params.clone(), vec![0.0, q0, 0.0, 0.0], 12).unwrap();
        let sol = solve(&p, None, &opts).unwrap();
        let c = costates(&p, &sol.traj).unwrap();
        for (a, b) in c.lambda.iter().zip(&sol.costate) {
            assert!((a - b).amax() <= 1e-9 * (1.0 + b.amax()));
        }
        demos.push(sol.traj);
        lambdas.push(c.lambda);
    }
    CartDemos {
        model,
        disc,
        params,
        demos,
        lambdas,
    }
}

#[test]
fn inverse_kkt_residual_vanishes_at_the_truth_and_its_gradient_is_exact() {
    let CartDemos {
        model,
        disc,
        params,
        demos,
        lambdas,
    } = cartpole_demos();
    let learn: Vec<usize> = (0..7).collect();
    for first_input in [false, true] {
        let r = kkt_residual(
            &model,
            &disc,
            &params,
            &learn,
            &demos,
            &lambdas,
            first_input,
        );
        println!(
            "KKT residual at the truth (first_input {first_input}): {:e}",
            r.value
        );
        assert!(r.value < 1e-16, "residual at θ*, λ*: {:e}", r.value);
    }
    // Away from the truth: the gradient in θ and λ against central differences.
    let mut theta: Vec<f64> = params.clone();
    for (j, &i) in learn.iter().enumerate() {
        theta[i] += 0.07 * (j as f64 - 3.0);
    }
    let lam: Vec<Vec<DVector<f64>>> = lambdas
        .iter()
        .map(|l| {
            l.iter()
                .enumerate()
                .map(|(t, v)| v.map(|a| a * 1.1 + 0.05 * (t as f64).sin()))
                .collect()
        })
        .collect();
    for first_input in [false, true] {
        let r = kkt_residual(&model, &disc, &theta, &learn, &demos, &lam, first_input);
        assert!(r.value > 1e-3);
        let f = |th: &[f64]| {
            let mut p = theta.clone();
            for (&i, v) in learn.iter().zip(th) {
                p[i] = *v;
            }
            kkt_residual(&model, &disc, &p, &learn, &demos, &lam, first_input).value
        };
        let th0: Vec<f64> = learn.iter().map(|&i| theta[i]).collect();
        let fd: Vec<f64> = (0..learn.len())
            .map(|i| central(&f, &th0, i, 1e-6 * th0[i].abs().max(1.0)))
            .collect();
        assert_close("dR/dθ", r.d_theta.as_slice(), &fd, 1e-6);
        // Every costate entry of demo 1 (the residual is quadratic in λ: FD is exact).
        let flat: Vec<f64> = lam[1].iter().flat_map(|v| v.iter().copied()).collect();
        let g = |z: &[f64]| {
            let mut l = lam.clone();
            for (t, v) in l[1].iter_mut().enumerate() {
                v.copy_from_slice(&z[t * 4..t * 4 + 4]);
            }
            kkt_residual(&model, &disc, &theta, &learn, &demos, &l, first_input).value
        };
        let fd: Vec<f64> = (0..flat.len())
            .map(|i| central(&g, &flat, i, 1e-4))
            .collect();
        let got: Vec<f64> = r.d_lambda[1]
            .iter()
            .flat_map(|v| v.iter().copied())
            .collect();
        assert_close("dR/dλ", &got, &fd, 1e-7);
    }
}

// ---------------------------------------------------------------------------------------------
// Policy cloning.

/// Three optimal pendulum demonstrations (T = 10), the imitation baselines' data.
const PENDULUM_DEMOS: &str = r#"
[[env]]
name = "pendulum"
horizon = 10
dt = 0.1
x0 = [[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0]]
[env.data]
source = "optimal"
"#;

/// Runs `method` (a `[[method]]` table) on the pendulum imitation data of [`PENDULUM_DEMOS`].
fn run_on_pendulum_demos(name: &str, method: &str) -> Ran {
    run_text(
        &format!("name = \"{name}\"\n{PENDULUM_DEMOS}{method}"),
        false,
    )
}

#[test]
fn policy_cloning_runs_and_its_losses_decrease() {
    let ran = run_on_pendulum_demos(
        "cloning",
        r#"[[method]]
name = "baseline.policy_cloning"
settings = { iterations = 400, lr = 1e-2, eval_every = 50 }
"#,
    );
    let label = "baseline.policy_cloning";
    let (s0, s1) = ran.first_last(label, "supervised_loss");
    let (l0, l1) = ran.first_last(label, "loss");
    report(label, "supervised_loss", (s0, s1));
    report(label, "loss", (l0, l1));
    assert!(s1 < 0.1 * s0, "supervised loss {s0:e} -> {s1:e}");
    assert!(l1 < 0.5 * l0, "rollout imitation loss {l0:e} -> {l1:e}");
    assert_eq!(ran.series(label, "loss").len(), 9);
    ran.assert_trajectories(label, 3);
}

#[test]
fn policy_cloning_supervised_gradient_matches_finite_differences() {
    let demos = cartpole_demos().demos;
    let data = pairs(&demos);
    assert_eq!(data.len(), 24);
    let net = Net::new(vec![4, 40, 1], Activation::Tanh);
    let theta: Vec<f64> = (0..net.param_count())
        .map(|i| 0.3 * ((i as f64) * 0.77).sin())
        .collect();
    for mean in [true, false] {
        let (loss, grad) = supervised_loss(&net, &theta, &data, mean);
        assert!(loss > 0.0);
        let f = |th: &[f64]| supervised_loss(&net, th, &data, mean).0;
        let fd: Vec<f64> = (0..theta.len())
            .map(|i| central(&f, &theta, i, 1e-6))
            .collect();
        assert_close("supervised gradient", &grad, &fd, 1e-7);
    }
}

// ---------------------------------------------------------------------------------------------
// GAIL (its gradients are checked against finite differences in its own module).

#[test]
fn gail_runs_its_discriminator_learns_and_its_rollouts_are_logged() {
    let ran = run_on_pendulum_demos(
        "gail",
        r#"[[method]]
name = "baseline.gail"
settings = { iterations = 200, lr = 1e-4, disc_lr = 1e-3, action_std = 0.3, policy_widths = [16, 16], discriminator_widths = [16, 16], eval_every = 50 }
"#,
    );
    let label = "baseline.gail";
    let (d0, d1) = ran.first_last(label, "disc_loss");
    report(label, "disc_loss", (d0, d1));
    // At D ≡ 1/2 the logistic loss is 2·log 2; a discriminator that separates the expert's pairs
    // from the policy's ends well below it.
    assert!(d0 > 1.0 && d1 < 0.5 * d0, "discriminator loss {d0} -> {d1}");
    assert_eq!(ran.series(label, "disc_loss").len(), 200);
    assert_eq!(ran.series(label, "loss").len(), 5);
    assert!(ran
        .series(label, "reward")
        .iter()
        .all(|(_, r)| r.is_finite() && *r > 0.0));
    ran.assert_trajectories(label, 3);
}

#[test]
fn gail_refuses_settings_it_cannot_run() {
    for (settings, says) in [
        ("rollouts = 1", "at least 2"),
        ("action_std = 0.0", "must be positive"),
        ("policy_widths = [16.5]", "not a whole layer width"),
        ("discriminator_widths = [1e12]", "not a whole layer width"),
        ("disc_steps = 0", "at least one step"),
    ] {
        let text = format!(
            "name = \"gail-bad\"\n[[env]]\nname = \"pendulum\"\nhorizon = 5\n[env.data]\nsource = \"optimal\"\n[[method]]\nname = \"baseline.gail\"\nsettings = {{ iterations = 2, {settings} }}\n"
        );
        let ran = run_text(&text, true);
        let run = ran.store.find_run(&ran.key("baseline.gail")).unwrap();
        assert_eq!(run.status, RunStatus::Failed, "{settings}");
        let err = run.error.unwrap_or_default();
        assert!(err.contains(says), "{settings}: {err}");
    }
}

// ---------------------------------------------------------------------------------------------
// DMDc.

const POINT_MASS_DATA: &str = r#"
[[env]]
name = "test.point_mass"
horizon = 10
dt = 0.1
x0 = [[1.0, 0.0], [-0.5, 0.3], [0.2, -1.0]]
[env.data]
source = "random_inputs"
inputs = [-1.0, 1.0]
"#;

#[test]
fn dmdc_closed_form_is_exact_on_a_linear_system_and_gradient_descent_approaches_it() {
    let text = format!(
        "name = \"dmdc\"\n{POINT_MASS_DATA}\n[[method]]\nname = \"baseline.dmdc\"\nsettings = {{ iterations = 3000, lr = 0.05 }}\n"
    );
    let ran = run_text(&text, false);
    let label = "baseline.dmdc";
    let ls_one = ran.series(label, "lstsq/one_step_loss");
    let ls_roll = ran.series(label, "lstsq/loss");
    println!(
        "dmdc: lstsq/one_step_loss {:e}, lstsq/loss {:e}",
        ls_one[0].1, ls_roll[0].1
    );
    assert!(ls_one[0].1 < 1e-24, "{ls_one:?}");
    assert!(ls_roll[0].1 < 1e-20, "{ls_roll:?}");
    let (l0, l1) = ran.first_last(label, "loss");
    let (o0, o1) = ran.first_last(label, "one_step_loss");
    let (d0, d1) = ran.first_last(label, "lstsq/distance");
    report(label, "loss", (l0, l1));
    report(label, "one_step_loss", (o0, o1));
    report(label, "lstsq/distance", (d0, d1));
    assert!(l1 < 1e-6 * l0 && o1 < 1e-6 * o0);
    assert!(d1 < 1e-3, "GD ends {d1:e} from the least-squares model");
    assert_eq!(ran.series(label, "loss").len(), 3001);
    ran.assert_trajectories(label, 3);

    // The closed form itself: the true A and B.
    let model = PointMass {
        info: ModelInfo::new(&["x", "v"], &["f"], &["m"]),
    };
    let disc = Discretization::euler(0.1);
    let trajs: Vec<Trajectory> = [[1.0, 0.0], [-0.5, 0.3]]
        .iter()
        .enumerate()
        .map(|(i, x0)| {
            let p = Problem::new(&model, disc, vec![2.0], x0.to_vec(), 4).unwrap();
            let u: Vec<DVector<f64>> = (0..4)
                .map(|t| DVector::from_element(1, ((t + 3 * i) as f64 * 1.3).sin()))
                .collect();
            p.rollout(&u).unwrap()
        })
        .collect();
    let ab = dmdc::least_squares(&transitions(&trajs)).unwrap();
    let truth = DMatrix::from_row_slice(2, 3, &[1.0, 0.1, 0.0, 0.0, 1.0, 0.05]);
    assert!((&ab - &truth).amax() < 1e-12, "{ab} vs {truth}");
}

#[test]
fn dmdc_divergence_fails_at_its_iteration_and_keeps_the_history() {
    let text = format!(
        "name = \"diverge\"\n{POINT_MASS_DATA}\n[[method]]\nname = \"baseline.dmdc\"\nsettings = {{ iterations = 5000, lr = 50.0 }}\n"
    );
    let ran = run_text(&text, true);
    let key = ran.key("baseline.dmdc");
    let run = ran.store.find_run(&key).unwrap();
    assert_eq!(run.status, RunStatus::Failed);
    let error = run.error.unwrap();
    println!("dmdc with lr 50: {error}");
    assert!(error.starts_with("iteration "), "{error}");
    let k: u64 = error["iteration ".len()..]
        .split(':')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let steps: Vec<u64> = ran
        .series("baseline.dmdc", "loss")
        .iter()
        .map(|r| r.0)
        .collect();
    assert!(
        k > 0 && steps == (0..k).collect::<Vec<_>>(),
        "failed at {k}, logged {steps:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// Neural SysID.

#[test]
fn nn_sysid_runs_and_its_losses_decrease() {
    let ran = run_text(
        r#"name = "nn"
[[env]]
name = "pendulum"
horizon = 10
dt = 0.05
x0 = [[0.0, 0.0], [0.5, 0.0], [-0.3, 0.5]]
[env.data]
source = "random_inputs"
inputs = [-3.0, 3.0]
[[method]]
name = "baseline.nn_sysid"
label = "one_step"
settings = { iterations = 300, lr = 1e-2, optimizer = "adam" }
[[method]]
name = "baseline.nn_sysid"
label = "rollout"
settings = { iterations = 300, lr = 1e-2, optimizer = "adam", objective = "rollout" }
"#,
        false,
    );
    for label in ["one_step", "rollout"] {
        let (o0, o1) = ran.first_last(label, "one_step_loss");
        let (l0, l1) = ran.first_last(label, "loss");
        report(
            &format!("baseline.nn_sysid ({label})"),
            "one_step_loss",
            (o0, o1),
        );
        report(&format!("baseline.nn_sysid ({label})"), "loss", (l0, l1));
        // Each objective drops by at least 5×, the other one at least 2×.
        let (own, other) = if label == "one_step" {
            (o1 / o0, l1 / l0)
        } else {
            (l1 / l0, o1 / o0)
        };
        assert!(
            own < 0.2 && other < 0.5,
            "{label}: one-step {o0:e} -> {o1:e}, rollout {l0:e} -> {l1:e}"
        );
        ran.assert_trajectories(label, 3);
    }
}

#[test]
fn nn_sysid_gradients_match_finite_differences() {
    let model = Pendulum::new();
    let disc = Discretization::euler(0.05);
    let trajs: Vec<Trajectory> = [[0.2, 0.0], [-0.4, 1.0]]
        .iter()
        .map(|x0| {
            let p =
                Problem::new(&model, disc, Pendulum::DEFAULTS.to_vec(), x0.to_vec(), 6).unwrap();
            let u: Vec<DVector<f64>> = (0..6)
                .map(|t| DVector::from_element(1, (t as f64 * 0.9).cos() * 2.0))
                .collect();
            p.rollout(&u).unwrap()
        })
        .collect();
    let net = Net::new(vec![3, 6, 2], Activation::Tanh);
    let theta: Vec<f64> = (0..net.param_count())
        .map(|i| 0.4 * ((i as f64) * 1.3 + 0.2).sin())
        .collect();
    let data = transitions(&trajs);
    let (_, g) = nn_sysid::one_step_loss(&net, &theta, &data, 2.0);
    let f = |th: &[f64]| nn_sysid::one_step_loss(&net, th, &data, 2.0).0;
    let fd: Vec<f64> = (0..theta.len())
        .map(|i| central(&f, &theta, i, 1e-6))
        .collect();
    assert_close("one-step gradient", &g, &fd, 1e-7);
    let (_, _, g) = nn_sysid::rollout_loss(&net, &theta, &trajs, true).unwrap();
    let f = |th: &[f64]| nn_sysid::rollout_loss(&net, th, &trajs, false).unwrap().0;
    let fd: Vec<f64> = (0..theta.len())
        .map(|i| central(&f, &theta, i, 1e-6))
        .collect();
    assert_close("BPTT gradient", &g, &fd, 1e-7);
}

// ---------------------------------------------------------------------------------------------
// GPS.

#[test]
fn gps_lowers_the_control_loss_on_a_small_cartpole_task() {
    // The reference control set-up of the cart-pole (spec §7.5), shortened.
    let ran = run_text(
        r#"name = "gps"
[[env]]
name = "cartpole"
horizon = 25
dt = 0.05
x0 = [0.0, 0.0, 0.0, 0.0]
params = { mc = 0.1, mp = 0.1, l = 1.0, wx = 0.1, wq = 0.6, wdx = 0.1, wdq = 0.1, wu = 0.3 }
[[method]]
name = "baseline.gps"
settings = { iterations = 20 }
"#,
        false,
    );
    let label = "baseline.gps";
    let (l0, l1) = ran.first_last(label, "loss");
    report(label, "loss", (l0, l1));
    let optimum = ran.series(label, "oc_optimum")[0].1;
    let v = ran.series(label, "constraint_violation");
    println!(
        "gps: OC optimum {optimum:.4}, constraint violation {:.3e} -> {:.3e}",
        v[0].1,
        v[v.len() - 1].1
    );
    assert!(l1.is_finite() && l1 < l0, "control loss {l0:e} -> {l1:e}");
    assert!(
        l1 >= optimum - 1e-6 * optimum.abs(),
        "{l1} below the optimum {optimum}"
    );
    assert_eq!(ran.series(label, "loss").len(), 21);
    ran.assert_trajectories(label, 1);
}

#[test]
fn gps_guided_model_derivatives_match_finite_differences() {
    let model = CartPole::new();
    let disc = Discretization::euler(0.05);
    let params = CartPole::DEFAULTS.to_vec();
    for act in [Activation::Tanh, Activation::Linear] {
        let net = Net::new(vec![4, 4, 4, 1], act);
        let w: Vec<f64> = (0..net.param_count())
            .map(|i| 0.5 * ((i as f64) * 0.61).cos())
            .collect();
        let lambda: Vec<DVector<f64>> = (0..5)
            .map(|t| DVector::from_element(1, 0.3 * t as f64 - 0.4))
            .collect();
        let guided = Guided::new(&model, &net, &w, &lambda, 7.0);
        let s = disc.stage(3);
        let (x, u) = ([0.3, 1.2, -0.4, 0.8], [0.7]);
        let lam = [0.2, -0.5, 1.1, 0.3];
        let d = guided.stage_derivs(&disc, s, &x, &u, &params, &lam, &[]);
        let j = guided.stage_jacobian(&disc, s, &x, &u, &params, &[]);
        // Gradient of the stage cost over (x, u).
        let z0: Vec<f64> = x.iter().chain(&u).copied().collect();
        let cost = |z: &[f64]| guided.stage_cost(s, &z[..4], &z[4..], &params);
        let fd: Vec<f64> = (0..5).map(|i| central(&cost, &z0, i, 1e-6)).collect();
        let got: Vec<f64> = d.cx.iter().chain(d.cu.iter()).copied().collect();
        assert_close("guided cost gradient", &got, &fd, 1e-7);
        let got_j: Vec<f64> = j.cx.iter().chain(j.cu.iter()).copied().collect();
        assert_close("stage_jacobian = stage_derivs", &got_j, &got, 1e-14);
        // Hessian of H = c + λ'f over (x, u): FD of its gradient c_z + f_zᵀλ.
        let grad_h = |z: &[f64], k: usize| -> f64 {
            let j = guided.stage_jacobian(&disc, s, &z[..4], &z[4..], &params, &[]);
            let lam_v = DVector::from_column_slice(&lam);
            let hx = &j.cx + j.fx.tr_mul(&lam_v);
            let hu = &j.cu + j.fu.tr_mul(&lam_v);
            if k < 4 {
                hx[k]
            } else {
                hu[k - 4]
            }
        };
        for row in 0..5 {
            let fd: Vec<f64> = (0..5)
                .map(|i| central(&|z: &[f64]| grad_h(z, row), &z0, i, 1e-5))
                .collect();
            let got: Vec<f64> = (0..5)
                .map(|i| match (row < 4, i < 4) {
                    (true, true) => d.hxx[(row, i)],
                    (true, false) => d.hxu[(row, 0)],
                    (false, true) => d.hxu[(i, 0)],
                    (false, false) => d.huu[(0, 0)],
                })
                .collect();
            assert_close(
                &format!("guided Hessian row {row} ({act:?})"),
                &got,
                &fd,
                1e-6,
            );
        }
        // The penalty reads the multipliers of its stage: c_u differs from the model's by
        // −λ_t − 2ρ(π − u), so stages 3 and 4 (λ 0.5 and 0.8) differ by exactly −0.3.
        let next = guided.stage_jacobian(&disc, disc.stage(4), &x, &u, &params, &[]);
        assert!(
            (next.cu[0] - j.cu[0] + 0.3).abs() < 1e-12,
            "{} vs {}",
            next.cu[0],
            j.cu[0]
        );
        // The supervised objective's gradient.
        let tr = Trajectory {
            x: (0..=5)
                .map(|t| DVector::from_fn(4, |i, _| 0.1 * (t + i) as f64))
                .collect(),
            u: (0..5)
                .map(|t| DVector::from_element(1, 0.2 * t as f64))
                .collect(),
        };
        let (trs, lams) = (vec![tr], vec![lambda.clone()]);
        let (_, g) = policy_objective(&net, &w, &trs, &lams, 7.0);
        let f = |th: &[f64]| policy_objective(&net, th, &trs, &lams, 7.0).0;
        let fd: Vec<f64> = (0..w.len()).map(|i| central(&f, &w, i, 1e-6)).collect();
        assert_close("policy objective gradient", &g, &fd, 1e-7);
    }
}

// ---------------------------------------------------------------------------------------------
// iLQR on the planning leaderboard.

#[test]
fn ilqr_logs_the_cost_of_solve_zero_as_loss() {
    let ran = run_text(
        r#"name = "ilqr"
[[env]]
name = "pendulum"
horizon = 15
x0 = [[0.0, 0.0], [1.0, 0.0]]
[[method]]
name = "oc.ilqr"
"#,
        false,
    );
    let loss = ran.series("oc.ilqr", "loss");
    let cost = ran.series("oc.ilqr", "solve0/cost");
    assert!(loss.len() >= 3);
    assert_eq!(loss, cost);
    assert!(loss[loss.len() - 1].1 < loss[0].1);
}
