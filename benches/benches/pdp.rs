//! PDP learning iterations on every environment and mode (issue 21's suite; issue 23's
//! targets): the first PDP method of each `experiments/pdp/` manifest, seed 0, run by the
//! method itself for its first [`ITERATIONS`] iterations from the manifest's start — warm
//! solves, auxiliary systems, the step and the metric logging, as in a run — on data generated
//! once beforehand (not timed), without the MCAP log; the metrics still buffered at the end
//! are flushed outside the timing.
//!
//! Run: `cargo bench -p oclab-benches --bench pdp`. Criterion's throughput is iterations/s.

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

fn iterations(c: &mut Criterion) {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    let experiments = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/pdp");
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("oclab.db")).unwrap();
    let cancel = AtomicBool::new(false);
    let mut group = c.benchmark_group("pdp_iteration");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5))
        .throughput(Throughput::Elements(ITERATIONS as u64));
    for (env, mode, file) in CASES {
        let path = experiments.join(format!("{file}.toml"));
        let m = manifest::load(&path, &registry).unwrap_or_else(|e| panic!("{e}"));
        let Some(spec) = m
            .runs
            .iter()
            .find(|r| r.method.plugin.starts_with("pdp.") && r.seed == m.seeds[0])
        else {
            panic!("{file}: no pdp run");
        };
        let mut settings = spec.method.settings.clone();
        settings
            .0
            .insert("iterations".into(), SettingValue::Int(ITERATIONS as i64));
        let demos = data::generate(&spec.env, spec.seed).unwrap();
        let task = task(spec, demos);
        let key = spec.key(CODE_VERSION);
        store
            .upsert_experiment(&spec.experiment, "", "", "")
            .unwrap();
        eprintln!(
            "pdp_iteration/{env}/{mode}: {} × {} ({file}.toml), {} learned values, {} demonstrations",
            spec.env.label,
            spec.method.label,
            task.learn.len(),
            task.data.len()
        );
        // Multi-demonstration imitation also with two threads (the demonstrations in parallel).
        let threads: &[usize] = if mode == "ioc" && task.data.len() > 1 {
            &[1, 2]
        } else {
            &[1]
        };
        for &threads in threads {
            let name = match threads {
                1 => format!("{env}/{mode}"),
                t => format!("{env}/{mode}/{t}_threads"),
            };
            group.bench_function(name, |b| {
                b.iter_custom(|samples| {
                    let mut total = Duration::ZERO;
                    for _ in 0..samples {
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
                        let mut ctx = RunContext::new(
                            &key,
                            &store,
                            spec.seed,
                            dir.path().join("run"),
                            spec.env.dt,
                            None,
                            &cancel,
                            ProgressBar::hidden(),
                            spec.iterate_every,
                        )
                        .with_threads(threads);
                        let start = Instant::now();
                        spec.method.method.run(&task, &settings, &mut ctx).unwrap();
                        total += start.elapsed();
                        ctx.flush().unwrap();
                    }
                    total
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, iterations);
criterion_main!(benches);
