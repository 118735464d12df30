//! PDP learning iterations on every environment and mode (issue 21's suite; issue 23's
//! targets): the first PDP method of each `experiments/pdp/` manifest, seed 0, run by the
//! method itself for its first [`ITERATIONS`] iterations from the manifest's start — warm
//! solves, auxiliary systems, the step and the metric logging, as in a run — on data generated
//! once beforehand (not timed), without the MCAP log; the metrics still buffered at the end
//! are flushed outside the timing. `pdp_iteration` times the first [`ITERATIONS`] iterations
//! (the cold solves from θ₀ included); `pdp_steady` times issue 23's rows [`ITERATIONS`]
//! iterations later in the run, where a run spends nearly all its iterations.
//!
//! Run: `cargo bench -p oclab-benches --bench pdp` (`-- pdp_steady` for the rows alone).
//! Criterion's throughput is iterations/s.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use indicatif::ProgressBar;
use oclab_core::identity::CODE_VERSION;
use oclab_core::runner::task;
use oclab_core::store::{host_name, NewRun, Store};
use oclab_core::{data, manifest, Registry, RunContext, SettingValue};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// Iterations per measured sample.
const ITERATIONS: usize = 10;

/// (environment, mode, manifest): the rows of issue 23's table and the other pairs.
const CASES: [(&str, &str, &str); 14] = [
    ("pendulum", "ioc", "pendulum_imitation"),
    ("cartpole", "ioc", "cartpole_imitation"),
    ("cartpole", "sysid", "cartpole_sysid"),
    ("cartpole", "control", "cartpole_control"),
    ("arm", "ioc", "arm_imitation"),
    ("arm", "sysid", "arm_sysid"),
    ("arm", "control", "arm_control"),
    ("quadrotor", "ioc", "quadrotor_imitation"),
    ("quadrotor", "sysid", "quadrotor_sysid"),
    ("quadrotor", "control", "quadrotor_planning"),
    ("rocket", "ioc", "rocket_imitation"),
    ("rocket", "sysid", "rocket_sysid"),
    ("rocket", "control", "rocket_landing"),
    ("pendulum", "ioc_T400", "pendulum_runtime"),
];

/// The rows of issue 23's table, timed in the steady state (see [`steady`]).
const ROWS: [&str; 6] = [
    "cartpole/ioc",
    "quadrotor/ioc",
    "rocket/ioc",
    "arm/ioc",
    "cartpole/sysid",
    "cartpole/control",
];

/// Iterations [`steady`] lets pass before the ones it times.
const SETTLE: usize = 20;

/// One case ready to run: the manifest's PDP run and its task (data generated).
struct Case {
    name: String,
    spec: oclab_core::manifest::RunSpec,
    task: oclab_core::Task,
}

fn cases(registry: &Registry) -> Vec<Case> {
    let experiments = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/pdp");
    CASES
        .iter()
        .map(|(env, mode, file)| {
            let path = experiments.join(format!("{file}.toml"));
            let m = manifest::load(&path, registry).unwrap_or_else(|e| panic!("{e}"));
            let Some(spec) = m
                .runs
                .iter()
                .find(|r| r.method.plugin.starts_with("pdp.") && r.seed == m.seeds[0])
            else {
                panic!("{file}: no pdp run");
            };
            let demos = data::generate(&spec.env, spec.seed).unwrap();
            let task = task(spec, demos);
            eprintln!(
                "pdp/{env}/{mode}: {} × {} ({file}.toml), {} learned values, {} demonstrations",
                spec.env.label,
                spec.method.label,
                task.learn.len(),
                task.data.len()
            );
            Case {
                name: format!("{env}/{mode}"),
                spec: spec.clone(),
                task,
            }
        })
        .collect()
}

/// Runs a case's method for `iterations` iterations into `store` and returns the time the
/// method took (the metrics still buffered at its end are flushed outside the timing).
fn timed_run(
    case: &Case,
    store: &Store,
    dir: &Path,
    iterations: usize,
    threads: usize,
) -> Duration {
    let spec = &case.spec;
    let mut settings = spec.method.settings.clone();
    settings
        .0
        .insert("iterations".into(), SettingValue::Int(iterations as i64));
    let key = spec.key(CODE_VERSION);
    store
        .upsert_experiment(&spec.experiment, "", "", "")
        .unwrap();
    store
        .begin_run(&NewRun {
            key: key.clone(),
            experiment: spec.experiment.clone(),
            env: spec.env.label.clone(),
            method: spec.method.label.clone(),
            seed: spec.seed,
            settings_json: String::new(),
            code_version: CODE_VERSION.into(),
            host: host_name(),
            pid: std::process::id(),
        })
        .unwrap();
    let cancel = AtomicBool::new(false);
    let mut ctx = RunContext::new(
        &key,
        store,
        spec.seed,
        dir.join("run"),
        spec.env.dt,
        None,
        &cancel,
        ProgressBar::hidden(),
        spec.iterate_every,
    )
    .with_threads(threads);
    let start = Instant::now();
    spec.method
        .method
        .run(&case.task, &settings, &mut ctx)
        .unwrap();
    let took = start.elapsed();
    ctx.flush().unwrap();
    took
}

/// The thread counts a case is timed with: imitation also with two (the demonstrations in
/// parallel; a single one makes its θ-blocks on the second thread).
fn threads(case: &Case) -> &'static [usize] {
    if case.name.ends_with("/ioc") {
        &[1, 2]
    } else {
        &[1]
    }
}

fn bench_name(case: &Case, threads: usize) -> String {
    match threads {
        1 => case.name.clone(),
        t => format!("{}/{t}_threads", case.name),
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry
}

/// A group of 10 samples of [`ITERATIONS`] iterations each (throughput: iterations/s),
/// measured for `seconds`.
fn group<'c>(
    c: &'c mut Criterion,
    name: &str,
    seconds: u64,
) -> criterion::BenchmarkGroup<'c, criterion::measurement::WallTime> {
    let mut group = c.benchmark_group(name);
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(seconds))
        .throughput(Throughput::Elements(ITERATIONS as u64));
    group
}

/// The first [`ITERATIONS`] iterations of every case, cold solves from θ₀ included.
fn iterations(c: &mut Criterion) {
    let registry = registry();
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("oclab.db")).unwrap();
    let mut group = group(c, "pdp_iteration", 5);
    for case in cases(&registry) {
        for &t in threads(&case) {
            group.bench_function(bench_name(&case, t), |b| {
                b.iter_custom(|samples| {
                    (0..samples)
                        .map(|_| timed_run(&case, &store, dir.path(), ITERATIONS, t))
                        .sum()
                })
            });
        }
    }
    group.finish();
}

/// Issue 23's rows in the steady state of a run: iterations [`SETTLE`] + 1 … [`SETTLE`] +
/// [`ITERATIONS`], as the time of a run of both minus that of a run of the first [`SETTLE`]
/// (the method is deterministic, so the shorter run is the longer one's beginning).
fn steady(c: &mut Criterion) {
    let registry = registry();
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("oclab.db")).unwrap();
    let mut group = group(c, "pdp_steady", 8);
    for case in cases(&registry)
        .into_iter()
        .filter(|c| ROWS.contains(&c.name.as_str()))
    {
        for &t in threads(&case) {
            group.bench_function(bench_name(&case, t), |b| {
                b.iter_custom(|samples| {
                    (0..samples)
                        .map(|_| {
                            let long = timed_run(&case, &store, dir.path(), SETTLE + ITERATIONS, t);
                            let short = timed_run(&case, &store, dir.path(), SETTLE, t);
                            long.saturating_sub(short)
                        })
                        .sum()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, iterations, steady);
criterion_main!(benches);
