//! Engine benchmarks (issue: optimal-control engine): a cold cart-pole solve (DDP and iLQR),
//! one PDP imitation iteration on the cart-pole (5 demonstrations, T = 30, 7 learned
//! parameters), and the cost of a solve and of the auxiliary system against the horizon
//! T = 25..400 (the slope is in the README's performance section), and one forward and
//! reverse pass of the baselines' networks at GAIL's sizes. That the Riccati loops
//! allocate nothing is a test (`platform/oc/src/alloc_tests.rs`), not a benchmark.
//!
//! Run: `cargo bench -p oclab-benches`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::DVector;
use oclab_envs::{ArmClosedForm, CartPole};
use oclab_methods::baselines::{Activation, Net};
use oclab_oc::{
    optimal_sensitivity, solve, solve_for_sensitivity, DdpOptions, Discretization, Hessian,
    Problem, Sensitivity, Trajectory,
};
use oclab_oc::{DynModel, ExpansionOrder, StageExpansion};
use std::hint::black_box;

fn cartpole_problem<'a>(model: &'a CartPole, params: &[f64], q0: f64) -> Problem<'a> {
    Problem::new(
        model,
        Discretization::euler(0.1),
        params.to_vec(),
        vec![0.0, q0, 0.0, 0.0],
        30,
    )
    .unwrap()
}

fn cold_solve(c: &mut Criterion) {
    let model = CartPole::new();
    let problem = cartpole_problem(&model, &CartPole::DEFAULTS, 0.0);
    let mut group = c.benchmark_group("cartpole_cold_solve");
    for (name, hessian) in [("ddp", Hessian::Exact), ("ilqr", Hessian::GaussNewton)] {
        let opts = DdpOptions {
            hessian,
            ..DdpOptions::default()
        };
        let iterations = solve(&problem, None, &opts).unwrap().iterations;
        eprintln!("cartpole_cold_solve/{name}: {iterations} iterations");
        group.bench_function(name, |b| {
            b.iter(|| black_box(solve(&problem, None, &opts).unwrap().cost))
        });
    }
    group.finish();
}

/// Imitation loss gradient of one demonstration: ‖ξ_θ − ξ_d‖² through the auxiliary system,
/// from the warm start `pdp.ioc` uses (the last optimum moved along the parameter step by its
/// sensitivity). Returns the new optimum's controls and sensitivity for the next warm start.
fn demo_gradient(
    problem: &Problem,
    warm: &(Vec<DVector<f64>>, Sensitivity),
    step: &DVector<f64>,
    demo: &Trajectory,
    wrt: &[usize],
) -> ((Vec<DVector<f64>>, Sensitivity), DVector<f64>) {
    let start = warm.1.predict_controls(&warm.0, step);
    let solved = solve_for_sensitivity(problem, Some(&start), &DdpOptions::default()).unwrap();
    let sens = solved.sensitivity(wrt).unwrap();
    let sol = solved.solution;
    let dx: Vec<_> = sol
        .traj
        .x
        .iter()
        .zip(&demo.x)
        .map(|(a, b)| (a - b) * 2.0)
        .collect();
    let du: Vec<_> = sol
        .traj
        .u
        .iter()
        .zip(&demo.u)
        .map(|(a, b)| (a - b) * 2.0)
        .collect();
    let grad = sens.chain(&dx, &du);
    ((sol.traj.u, sens), grad)
}

fn pdp_iteration(c: &mut Criterion) {
    let model = CartPole::new();
    let truth = CartPole::DEFAULTS.to_vec();
    let starts = [0.0, -0.5, -0.25, 0.25, 0.5];
    let demos: Vec<Trajectory> = starts
        .iter()
        .map(|&q0| {
            solve(
                &cartpole_problem(&model, &truth, q0),
                None,
                &DdpOptions::default(),
            )
            .unwrap()
            .traj
        })
        .collect();
    let wrt: Vec<usize> = (0..7).collect(); // mc, mp, l, wx, wq, wdx, wdq
    let mut theta = truth.clone();
    for (i, v) in theta.iter_mut().take(7).enumerate() {
        *v += 0.05 * if i % 2 == 0 { 1.0 } else { -1.0 };
    }
    let mut warm: Vec<(Vec<DVector<f64>>, Sensitivity)> = starts
        .iter()
        .map(|&q0| {
            let problem = cartpole_problem(&model, &theta, q0);
            let solved = solve_for_sensitivity(&problem, None, &DdpOptions::default()).unwrap();
            let sens = solved.sensitivity(&wrt).unwrap();
            (solved.solution.traj.u, sens)
        })
        .collect();
    let mut step = DVector::zeros(wrt.len());
    c.bench_function("cartpole_pdp_imitation_iteration", |b| {
        b.iter(|| {
            let mut grad = DVector::zeros(wrt.len());
            for (k, &q0) in starts.iter().enumerate() {
                let problem = cartpole_problem(&model, &theta, q0);
                let (next, g) = demo_gradient(&problem, &warm[k], &step, &demos[k], &wrt);
                warm[k] = next;
                grad += g;
            }
            // A small gradient step, as learning does: the next solve is warm, not identical.
            step = grad.clone() * (-1e-4 / (1.0 + grad.norm()));
            for (j, &i) in wrt.iter().enumerate() {
                theta[i] += step[j];
            }
            black_box(grad)
        })
    });
}

/// The auxiliary system on the arm (g = 0: no unstable equilibrium, so long horizons stay
/// well conditioned for a shooting solver), all 8 non-gravity parameters.
fn aux_vs_horizon(c: &mut Criterion) {
    let model = ArmClosedForm::new();
    let wrt: Vec<usize> = (0..8).collect();
    let mut group = c.benchmark_group("arm_auxiliary_system");
    for horizon in [25, 50, 100, 200, 400] {
        let dt = 3.5 / horizon as f64;
        let problem = Problem::new(
            &model,
            Discretization::euler(dt),
            ArmClosedForm::DEFAULTS.to_vec(),
            vec![-1.5, 0.0, 0.0, 0.0],
            horizon,
        )
        .unwrap();
        let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
        group.bench_with_input(BenchmarkId::from_parameter(horizon), &horizon, |b, _| {
            b.iter(|| black_box(optimal_sensitivity(&problem, &sol, &wrt).unwrap()))
        });
    }
    group.finish();
}

/// A cold DDP solve of the arm reach against the horizon (same set-up as the auxiliary system).
fn solve_vs_horizon(c: &mut Criterion) {
    let model = ArmClosedForm::new();
    let mut group = c.benchmark_group("arm_cold_solve");
    for horizon in [25, 50, 100, 200, 400] {
        let dt = 3.5 / horizon as f64;
        let problem = Problem::new(
            &model,
            Discretization::euler(dt),
            ArmClosedForm::DEFAULTS.to_vec(),
            vec![-1.5, 0.0, 0.0, 0.0],
            horizon,
        )
        .unwrap();
        let iterations = solve(&problem, None, &DdpOptions::default())
            .unwrap()
            .iterations;
        eprintln!("arm_cold_solve/{horizon}: {iterations} DDP iterations");
        group.bench_with_input(BenchmarkId::from_parameter(horizon), &horizon, |b, _| {
            b.iter(|| black_box(solve(&problem, None, &DdpOptions::default()).unwrap().cost))
        });
    }
    group.finish();
}

fn derivatives(c: &mut Criterion) {
    let model = CartPole::new();
    let disc = Discretization::euler(0.1);
    let (x, u, lam) = ([0.1, 0.5, -0.2, 0.3], [1.5], [0.3, -0.2, 0.5, 0.1]);
    let p = CartPole::DEFAULTS;
    let all: Vec<usize> = (0..7).collect();
    let s = disc.stage(0);
    let mut group = c.benchmark_group("cartpole_stage");
    group.bench_function("step", |b| {
        b.iter(|| black_box(DynModel::step(&model, &disc, s, &x, &u, &p)))
    });
    group.bench_function("jacobian", |b| {
        b.iter(|| black_box(model.stage_jacobian(&disc, s, &x, &u, &p, &[])))
    });
    // SysID's per-stage work (`rollout_sensitivity`): the Jacobians with all 7 θ columns.
    group.bench_function("jacobian_theta7", |b| {
        b.iter(|| black_box(model.stage_jacobian(&disc, s, &x, &u, &p, &all)))
    });
    group.bench_function("hessian_xu", |b| {
        b.iter(|| black_box(model.stage_derivs(&disc, s, &x, &u, &p, &lam, &[])))
    });
    group.bench_function("hessian_xu_theta7", |b| {
        b.iter(|| black_box(model.stage_derivs(&disc, s, &x, &u, &p, &lam, &all)))
    });
    // The solver's per-iterate expansion, per stage (30 stages in one call).
    let xs = vec![DVector::from_column_slice(&x); 30];
    let us = vec![DVector::from_column_slice(&u); 30];
    let mut exp = vec![StageExpansion::zeros(4, 1); 30];
    for (name, order) in [
        ("expansion_first_order_x30", ExpansionOrder::First),
        ("expansion_gauss_newton_x30", ExpansionOrder::GaussNewton),
        ("expansion_x30", ExpansionOrder::Exact),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                model.stage_expansions(&disc, &xs, &us, &p, order, &mut exp);
                black_box(exp[0].cost)
            })
        });
    }
    group.finish();
}

/// One sample through GAIL's networks on the arm (thesis §3.10.2 sizes): the policy
/// 4–400–300–2 (ReLU) and the discriminator 6–400–300–1 (tanh), forward with the tape, then the
/// reverse pass of a unit cotangent.
fn networks(c: &mut Criterion) {
    let mut group = c.benchmark_group("gail_network_sample");
    for (name, sizes, activation) in [
        (
            "policy_4_400_300_2_relu",
            vec![4, 400, 300, 2],
            Activation::Relu,
        ),
        (
            "discriminator_6_400_300_1_tanh",
            vec![6, 400, 300, 1],
            Activation::Tanh,
        ),
    ] {
        let net = Net::new(sizes.clone(), activation);
        let theta: Vec<f64> = (0..net.param_count())
            .map(|i| ((i * 7919) % 1000) as f64 / 1000.0 - 0.5)
            .map(|v| v * 0.1)
            .collect();
        let input: Vec<f64> = (0..sizes[0]).map(|i| 0.3 * i as f64 - 0.5).collect();
        let out_bar = vec![1.0; *sizes.last().unwrap()];
        let mut theta_bar = vec![0.0; theta.len()];
        group.bench_function(format!("{name}_forward"), |b| {
            b.iter(|| black_box(net.forward_tape(black_box(&input), &theta)))
        });
        group.bench_function(format!("{name}_forward_backward"), |b| {
            b.iter(|| {
                let tape = net.forward_tape(black_box(&input), &theta);
                black_box(net.backward(&tape, &theta, &out_bar, &mut theta_bar))
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = engine;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = derivatives, cold_solve, pdp_iteration, aux_vs_horizon, solve_vs_horizon, networks
}
criterion_main!(engine);
