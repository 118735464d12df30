//! The engine on every environment (issue 21's suite): a cold DDP solve and the auxiliary
//! system (the optimal trajectory's sensitivity to all of θ) against the horizon T = 25 … 400,
//! the time span of each environment's reference task kept (dt = T₀ dt₀ / T), from its
//! reference initial state and its own cold-start guess (hover thrust …).
//!
//! Run: `cargo bench -p oclab-benches --bench environments`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use oclab_core::{Registry, Settings};
use oclab_oc::{optimal_sensitivity, solve, DdpOptions, Discretization, Problem};
use std::hint::black_box;
use std::time::Duration;

const ENVS: [&str; 5] = ["pendulum", "cartpole", "arm", "quadrotor", "rocket"];
const HORIZONS: [usize; 5] = [25, 50, 100, 200, 400];

fn engine(c: &mut Criterion) {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    let opts = DdpOptions::default();
    for name in ENVS {
        let env = registry.env(name).expect("registered");
        let built = env
            .build(&Settings::defaults(&env.options()))
            .expect("default options build");
        let theta: Vec<f64> = built.params.iter().map(|p| p.default).collect();
        let wrt: Vec<usize> = (0..theta.len()).collect();
        let span = built.dt * built.horizon as f64;
        let mut solves = c.benchmark_group(format!("solve/{name}"));
        solves
            .sample_size(10)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        let mut problems = Vec::new();
        for horizon in HORIZONS {
            let disc = Discretization::euler(span / horizon as f64);
            let problem = Problem::new(
                built.model.as_ref(),
                disc,
                theta.clone(),
                built.x0.clone(),
                horizon,
            )
            .unwrap();
            let guess = built.cold_start(&theta, horizon);
            let solved = match solve(&problem, guess.as_deref(), &opts) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("solve/{name}/{horizon}: no solution ({e}); left out");
                    continue;
                }
            };
            eprintln!(
                "solve/{name}/{horizon}: {} DDP iterations",
                solved.iterations
            );
            solves.bench_with_input(BenchmarkId::from_parameter(horizon), &horizon, |b, _| {
                b.iter(|| black_box(solve(&problem, guess.as_deref(), &opts).unwrap().cost))
            });
            problems.push((horizon, problem, solved));
        }
        solves.finish();
        let mut aux = c.benchmark_group(format!("auxiliary/{name}"));
        aux.sample_size(10)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        for (horizon, problem, solved) in &problems {
            aux.bench_with_input(BenchmarkId::from_parameter(horizon), horizon, |b, _| {
                b.iter(|| black_box(optimal_sensitivity(problem, solved, &wrt).unwrap()))
            });
        }
        aux.finish();
    }
}

criterion_group!(benches, engine);
criterion_main!(benches);
